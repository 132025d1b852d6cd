"""One library function per command, each returning a result object; progress goes through
callbacks the command line gives (no printing here)."""
