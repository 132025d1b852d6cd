"""Reports and figures: computing never draws; these modules only format and draw."""

from __future__ import annotations

import math


def format_beta(beta: float | str) -> str:
    """beta for people: 'inf' for an infinite beta (a float, or the string a schedule's meta holds)."""
    return "inf" if beta == "inf" or (isinstance(beta, float) and math.isinf(beta)) else f"{beta:g}"
