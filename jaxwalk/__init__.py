"""jaxwalk: periodic gaits of planar walking machines with force-based contact.

The public names below are loaded on first use, so that `jaxwalk --help`, a bad
command line and `import jaxwalk` itself start without importing JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the module that defines it
_WHERE = {
    "BlockRunner": "_batch",
    "batched_rollout": "_batch",
    "compile_batched": "_batch",
    "CellMapResult": "_cellmap",
    "cellmap": "_cellmap",
    "Config": "_config",
    "ConfigError": "_config",
    "load_config": "_config",
    "make_config": "_config",
    "ContactLaw": "_contact",
    "Ground": "_contact",
    "friction_coefficient": "_contact",
    "normal_force": "_contact",
    "arclength_continuation": "_continuation",
    "study_continuation": "_continuation",
    "design_problem": "_design",
    "gradient_design": "_design",
    "nelder_mead": "_design",
    "Gates": "_dynamics",
    "accelerations": "_dynamics",
    "kinetic_energy": "_dynamics",
    "mass_matrix": "_dynamics",
    "potential_energy": "_dynamics",
    "total_energy": "_dynamics",
    "vector_field": "_dynamics",
    "HIP": "_model",
    "Model": "_model",
    "ModelBuilder": "_model",
    "Structure": "_model",
    "RolloutResult": "_rollout",
    "Trajectory": "_rollout",
    "compile_simulate": "_rollout",
    "rollout": "_rollout",
    "simulate": "_rollout",
    "config_fixed_point": "_stepmap",
    "refine": "_stepmap",
    "section_map": "_stepmap",
    "OUTCOME_NAMES": "_strategies",
    "PHASE_NAMES": "_strategies",
    "REASON_NAMES": "_strategies",
    "FailureDetection": "_strategies",
    "GroundClearance": "_strategies",
    "Periodicity": "_strategies",
    "PhaseBookkeeping": "_strategies",
    "RolloutOptions": "_strategies",
    "Strategy": "_strategies",
    "WALKERS": "walkers",
    # the studies
    "robustness": "_robustness",
    "sweep": "_sweep",
    "config_report": "_report",
    "cellmap_report": "_report",
    "step_report": "_report",
    "configure": "_setup",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'jaxwalk' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


if TYPE_CHECKING:  # what static tools see: the same names, imported
    from ._batch import BlockRunner as BlockRunner
    from ._batch import batched_rollout as batched_rollout
    from ._batch import compile_batched as compile_batched
    from ._cellmap import CellMapResult as CellMapResult
    from ._cellmap import cellmap as cellmap
    from ._config import Config as Config
    from ._config import ConfigError as ConfigError
    from ._config import load_config as load_config
    from ._config import make_config as make_config
    from ._contact import ContactLaw as ContactLaw
    from ._contact import Ground as Ground
    from ._contact import friction_coefficient as friction_coefficient
    from ._contact import normal_force as normal_force
    from ._continuation import arclength_continuation as arclength_continuation
    from ._continuation import study_continuation as study_continuation
    from ._design import design_problem as design_problem
    from ._design import gradient_design as gradient_design
    from ._design import nelder_mead as nelder_mead
    from ._dynamics import Gates as Gates
    from ._dynamics import accelerations as accelerations
    from ._dynamics import kinetic_energy as kinetic_energy
    from ._dynamics import mass_matrix as mass_matrix
    from ._dynamics import potential_energy as potential_energy
    from ._dynamics import total_energy as total_energy
    from ._dynamics import vector_field as vector_field
    from ._model import HIP as HIP
    from ._model import Model as Model
    from ._model import ModelBuilder as ModelBuilder
    from ._model import Structure as Structure
    from ._report import cellmap_report as cellmap_report
    from ._report import config_report as config_report
    from ._report import step_report as step_report
    from ._robustness import robustness as robustness
    from ._rollout import RolloutResult as RolloutResult
    from ._rollout import Trajectory as Trajectory
    from ._rollout import compile_simulate as compile_simulate
    from ._rollout import rollout as rollout
    from ._rollout import simulate as simulate
    from ._setup import configure as configure
    from ._stepmap import config_fixed_point as config_fixed_point
    from ._stepmap import refine as refine
    from ._stepmap import section_map as section_map
    from ._strategies import OUTCOME_NAMES as OUTCOME_NAMES
    from ._strategies import PHASE_NAMES as PHASE_NAMES
    from ._strategies import REASON_NAMES as REASON_NAMES
    from ._strategies import FailureDetection as FailureDetection
    from ._strategies import GroundClearance as GroundClearance
    from ._strategies import Periodicity as Periodicity
    from ._strategies import PhaseBookkeeping as PhaseBookkeeping
    from ._strategies import RolloutOptions as RolloutOptions
    from ._strategies import Strategy as Strategy
    from ._sweep import sweep as sweep
    from .walkers import WALKERS as WALKERS
