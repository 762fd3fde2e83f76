"""The walkers jaxwalk ships, by name."""

from ._compass import COMPASS as COMPASS
from ._flatfoot import FLATFOOT as FLATFOOT

WALKERS = {w.name: w for w in (COMPASS, FLATFOOT)}
