"""The walkers jaxwalk ships, by name."""

from ._compass import COMPASS as COMPASS
from ._flatfoot import FLATFOOT as FLATFOOT
from ._kneed import KNEED as KNEED

WALKERS = {w.name: w for w in (COMPASS, FLATFOOT, KNEED)}
