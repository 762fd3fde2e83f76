#!/bin/sh
# The pictures of the README and the docs pages (run from the repository root,
# jaxwalk installed).
set -e
jaxwalk plot stick configs/flatfoot.toml --out docs/img/flatfoot_stick.png
jaxwalk plot stick configs/kneed_walking.toml --out docs/img/kneed_stick.png
jaxwalk cellmap configs/flatfoot.toml --out results/flatfoot
jaxwalk plot cellmap results/flatfoot --out docs/img/flatfoot_cellmap.png
jaxwalk cellmap configs/compass.toml --out results/compass
jaxwalk plot cellmap results/compass --out docs/img/compass_cellmap.png
