"""One library function per command, returning a result object; no printing (progress through callbacks)."""
