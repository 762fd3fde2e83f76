"""Configs: TOML files, one per walker and study, validated before anything runs.

A config has these sections (every key is documented in `configs/README.md` and
by `jaxwalk keys WALKER`):

- `[walker]`: `type`: a shipped walker's name (see `jaxwalk.WALKERS`), a walker
  of the user's own (`"path/to/file.py:NAME"`, `"package.module:NAME"` or an
  entry point of the group `jaxwalk.walkers`; see `jaxwalk.load_walker`), and,
  in records, `sha256` of the file that defines such a walker.
- `[params]`: the walker's model parameters.
- `[contact]`: the contact law (Hunt-Crossley stiffness and damping, friction).
- `[ground]`: slope, gravity and the optional step block.
- `[initial]`: the walker's (reduced) initial state.
- `[strategies]`: which event strategies the walker runs (those it has).
- `[integrate]`, `[events]`, `[periodicity]`, `[output]`: options of the rollout.
- further sections of the studies (for example `[grid]`) where a command reads them.

Every problem is reported as a [`ConfigError`][] whose message names the key, the
value and what is allowed, in one line.
"""

from ._grid import Axis, parse_grid
from ._keys import describe_keys
from ._make import Config, config_from_dict, load_config, make_config
from ._params import check_values, resolve_param
from ._reading import (
    apply_overrides,
    bundled_configs,
    parse_override,
    read_toml,
    resolve_path,
)
from ._schema import (
    CELLMAP_KEYS,
    MODEL_SECTIONS,
    OPTIMIZE_KEYS,
    OPTION_FIELDS,
    OPTION_KEYS,
    REFINE_KEYS,
    STUDY_SECTIONS,
    SWEEP_KEYS,
    ConfigError,
)

__all__ = ["CELLMAP_KEYS", "MODEL_SECTIONS", "OPTIMIZE_KEYS", "OPTION_FIELDS",
           "OPTION_KEYS", "REFINE_KEYS", "STUDY_SECTIONS", "SWEEP_KEYS", "Axis",
           "Config", "ConfigError", "apply_overrides", "bundled_configs",
           "check_values", "config_from_dict", "describe_keys", "load_config",
           "make_config", "parse_grid", "parse_override", "read_toml",
           "resolve_param", "resolve_path"]
