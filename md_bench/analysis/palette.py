"""One method -> colour map for every figure of every command, colour-blind safe, the same across commands.

The colours are Okabe & Ito's eight (less yellow, too pale on white) and four of Paul Tol's muted set, both
designed to stay apart under the common colour-vision deficiencies. DreamerV3 (blue) and Mind Dreamer
(vermillion; `md` and its 15-step horizon `md_h15`) are reserved: no other method is ever given them.
Known methods have fixed colours; any other method gets one from a hash of its id, so it keeps its colour
whatever else is loaded, and only when two such methods hash alike in one figure does the later one
(alphabetically) move to the next free colour.
The key is the method id, so `--label OLD=NEW` renames without recolouring; a method renamed with
`--label N:OLD=NEW` is keyed by its new id (`DreamerV3 (published)` has a colour of its own).
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Iterable

__all__ = ["DREAMERV3", "GUIDE", "MD", "colour_of", "method_colours", "method_dash"]

DREAMERV3 = "#0072B2"  # reserved: DreamerV3 (Okabe-Ito blue)
MD = "#D55E00"  # reserved: Mind Dreamer (Okabe-Ito vermillion)
GUIDE = "#595959"  # threshold lines and other guides: darker than any method's colour
_KNOWN: dict[str, str] = {
    "dreamerv3": DREAMERV3,
    "md": MD,
    "mdh15": MD,
    "dreamerv3published": "#56B4E9",  # sky blue, beside our DreamerV3's blue
    "mdh10": "#E69F00",  # orange
    "mdh5": "#CC79A7",  # reddish purple
    "dreamerv2": "#009E73",  # bluish green
    "plan2explore": "#000000",
    "drqv2": "#882255",  # Tol wine
    "curl": "#44AA99",  # Tol teal
    "sac": "#999933",  # Tol olive
    "ppo": "#332288",  # Tol indigo
    "ppofixhp": "#332288",
    "expert": "#000000",
    "random": "#999933",
    # the Three-Ring ladder's arms: the first two keep the colours of their committed figures; the later
    # ones share colours only with DMC baselines, which never stand in one figure with them
    "dreamerv3oracle": "#56B4E9",
    "mdliteral": "#CC79A7",
    "dreamerv3coverage": "#E69F00",
    "mdidentityg": "#009E73",
    "mdonlinepsi": "#332288",
    "mdguarded": "#882255",
}
# Colours a method without a fixed one may get (never the reserved two), in probing order.
_POOL: tuple[str, ...] = (
    "#56B4E9",
    "#E69F00",
    "#CC79A7",
    "#009E73",
    "#882255",
    "#44AA99",
    "#999933",
    "#332288",
    "#000000",
)


def _key(method: str) -> str:
    """`DreamerV3 (published)` -> `dreamerv3published`, `md_h15` -> `mdh15`."""
    return re.sub(r"[^a-z0-9]", "", method.lower())


def colour_of(method: str) -> str:
    """The colour a method has on its own (fixed, or from the hash of its id)."""
    key = _key(method)
    if key in _KNOWN:
        return _KNOWN[key]
    return _POOL[zlib.crc32(key.encode()) % len(_POOL)]


def method_colours(methods: Iterable[str]) -> dict[str, str]:
    """Colours of the methods of one figure: `colour_of` each, moving a hash collision to a free colour.

    Known methods keep theirs; among the others, in alphabetical order, one whose colour is already taken
    in the figure moves to the next pool colour not taken, so no two lines share a colour while the pool
    lasts (9 colours beyond the reserved two).
    """
    methods = list(dict.fromkeys(methods))
    out: dict[str, str] = {}
    fixed = [m for m in methods if _key(m) in _KNOWN]
    for m in fixed:
        out[m] = colour_of(m)
    for m in sorted(m for m in methods if m not in out):
        colour = colour_of(m)
        taken = set(out.values())
        if colour in taken:
            start = _POOL.index(colour)
            free = [c for c in _POOL[start:] + _POOL[:start] if c not in taken]
            colour = free[0] if free else colour
        out[m] = colour
    return {m: out[m] for m in methods}


def method_dash(method: str) -> str:
    """Mind Dreamer solid, every other method dashed (the paper's figures)."""
    return "-" if _key(method).startswith("md") else "--"
