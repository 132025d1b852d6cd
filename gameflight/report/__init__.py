"""Reports and figures: computing never draws; these modules only format and draw."""

from __future__ import annotations

import math


def pyplot():
    """matplotlib's pyplot on the Agg backend, drawing every text literally.

    Texts drawn from a file (a STATUSTEXT, a file name, a summary's reason, a mission name) are not
    gameflight's: with mathtext on, a ``$`` pair in one is parsed as TeX and a bad one (``$\\nope{$``) raised
    ValueError out of ``savefig`` (issue 22 item 9). Off (``text.parse_math``, ``text.usetex``) for every figure;
    no label of gameflight's uses mathtext.
    """
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["text.parse_math"] = False
    matplotlib.rcParams["text.usetex"] = False
    import matplotlib.pyplot as plt

    return plt


def format_beta(beta: float | str) -> str:
    """beta for people: 'inf' for an infinite beta (a float, or the string a schedule's meta holds)."""
    return "inf" if beta == "inf" or (isinstance(beta, float) and math.isinf(beta)) else f"{beta:g}"
