"""The walkers jaxwalk ships, by name."""

from ._compass import COMPASS as COMPASS

WALKERS = {w.name: w for w in (COMPASS,)}
