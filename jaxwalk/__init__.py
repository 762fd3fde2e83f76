"""jaxwalk: periodic gaits of planar walking machines with force-based contact.

The public names below are loaded on first use, so that `jaxwalk --help`, a bad
command line and `import jaxwalk` itself start without importing JAX.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import attach
from ._version import __version__ as __version__

# public name -> the module that defines it
_WHERE = {
    "BlockRunner": "_sim._batch",
    "batched_rollout": "_sim._batch",
    "CellMapResult": "_studies._mapfiles",
    "cellmap": "_studies._cellmap",
    "Config": "_config",
    "ConfigError": "_config",
    "load_config": "_config",
    "make_config": "_config",
    "ContactLaw": "_physics._contact",
    "Ground": "_physics._contact",
    "friction_coefficient": "_physics._contact",
    "normal_force": "_physics._contact",
    "arclength_continuation": "_studies._continuation",
    "study_continuation": "_studies._continuation",
    "design_problem": "_studies._design",
    "gradient_design": "_studies._design",
    "nelder_mead": "_studies._design",
    "Gates": "_physics._dynamics",
    "accelerations": "_physics._dynamics",
    "kinetic_energy": "_physics._dynamics",
    "mass_matrix": "_physics._dynamics",
    "potential_energy": "_physics._dynamics",
    "total_energy": "_physics._dynamics",
    "vector_field": "_physics._dynamics",
    "HIP": "_physics._model",
    "Model": "_physics._model",
    "ModelBuilder": "_physics._model",
    "Structure": "_physics._model",
    "RolloutResult": "_sim._rollout",
    "Trajectory": "_sim._rollout",
    "compile_simulate": "_sim._rollout",
    "rollout": "_sim._rollout",
    "simulate": "_sim._rollout",
    "config_fixed_point": "_studies._stepmap",
    "refine": "_studies._stepmap",
    "section_map": "_studies._section",
    "OUTCOME_NAMES": "_sim._strategies",
    "Outcome": "_sim._strategies",
    "Reason": "_sim._strategies",
    "PHASE_NAMES": "_sim._strategies",
    "REASON_NAMES": "_sim._strategies",
    "FailureDetection": "_sim._strategies",
    "GroundClearance": "_sim._strategies",
    "Periodicity": "_sim._strategies",
    "PhaseBookkeeping": "_sim._strategies",
    "RolloutOptions": "_sim._strategies",
    "Strategy": "_sim._strategies",
    "WALKERS": "walkers",
    # writing a walker
    "Walker": "walkers._base",
    "Param": "walkers._base",
    "solve_root": "walkers._base",
    "contact_law": "walkers._base",
    "ground": "walkers._base",
    "positive": "walkers._base",
    "nonnegative": "walkers._base",
    "strategy_choice": "walkers._base",
    "hip_angle": "walkers._base",
    "STRATEGY_KEYS": "walkers._base",
    "CONTACT_PARAMS": "walkers._base",
    "GROUND_PARAMS": "walkers._base",
    "load_walker": "walkers._load",
    "WalkerError": "walkers._load",
    "default_strategies": "_sim._strategies",
    "mark_names": "_sim._strategies",
    "reason_detail": "_sim._strategies",
    "set_mark": "_sim._strategies",
    "landing_compression": "_sim._strategies",
    "START_KEY": "_sim._strategies",
    "KneeLock": "_sim._actuation",
    "AnkleActuation": "_sim._actuation",
    "HipActuation": "_sim._actuation",
    "ACTUATOR_LAWS": "_physics._model",
    # the studies
    "Record": "_studies._record",
    "RobustnessResult": "_studies._robustness",
    "SweepResult": "_studies._sweep",
    "StudyBranch": "_studies._continuation",
    "ArclengthBranch": "_studies._continuation",
    "DesignResult": "_studies._design",
    "GradientDesignResult": "_studies._design",
    "GaitReport": "_studies._report",
    "NewtonResult": "_studies._stepmap",
    "FixedPoint": "_studies._stepmap",
    "robustness": "_studies._robustness",
    "sweep": "_studies._sweep",
    "config_report": "_studies._report",
    "cellmap_report": "_studies._report",
    "step_report": "_studies._report",
    "step_energy_breakdown": "_studies._report",
    "configure": "_setup",
    "main": "_cli",
    "CPU_COMPILER_OPTIONS": "_setup",
}

__all__ = sorted(_WHERE)


__getattr__, __dir__ = attach(__name__, _WHERE)


if TYPE_CHECKING:  # what static tools see: the same names, imported
    from ._cli import main as main
    from ._config import Config as Config
    from ._config import ConfigError as ConfigError
    from ._config import load_config as load_config
    from ._config import make_config as make_config
    from ._physics._contact import ContactLaw as ContactLaw
    from ._physics._contact import Ground as Ground
    from ._physics._contact import friction_coefficient as friction_coefficient
    from ._physics._contact import normal_force as normal_force
    from ._physics._dynamics import Gates as Gates
    from ._physics._dynamics import accelerations as accelerations
    from ._physics._dynamics import kinetic_energy as kinetic_energy
    from ._physics._dynamics import mass_matrix as mass_matrix
    from ._physics._dynamics import potential_energy as potential_energy
    from ._physics._dynamics import total_energy as total_energy
    from ._physics._dynamics import vector_field as vector_field
    from ._physics._model import ACTUATOR_LAWS as ACTUATOR_LAWS
    from ._physics._model import HIP as HIP
    from ._physics._model import Model as Model
    from ._physics._model import ModelBuilder as ModelBuilder
    from ._physics._model import Structure as Structure
    from ._setup import CPU_COMPILER_OPTIONS as CPU_COMPILER_OPTIONS
    from ._setup import configure as configure
    from ._sim._actuation import AnkleActuation as AnkleActuation
    from ._sim._actuation import HipActuation as HipActuation
    from ._sim._actuation import KneeLock as KneeLock
    from ._sim._batch import BlockRunner as BlockRunner
    from ._sim._batch import batched_rollout as batched_rollout
    from ._sim._rollout import RolloutResult as RolloutResult
    from ._sim._rollout import Trajectory as Trajectory
    from ._sim._rollout import compile_simulate as compile_simulate
    from ._sim._rollout import rollout as rollout
    from ._sim._rollout import simulate as simulate
    from ._sim._strategies import OUTCOME_NAMES as OUTCOME_NAMES
    from ._sim._strategies import PHASE_NAMES as PHASE_NAMES
    from ._sim._strategies import REASON_NAMES as REASON_NAMES
    from ._sim._strategies import START_KEY as START_KEY
    from ._sim._strategies import FailureDetection as FailureDetection
    from ._sim._strategies import GroundClearance as GroundClearance
    from ._sim._strategies import Outcome as Outcome
    from ._sim._strategies import Periodicity as Periodicity
    from ._sim._strategies import PhaseBookkeeping as PhaseBookkeeping
    from ._sim._strategies import Reason as Reason
    from ._sim._strategies import RolloutOptions as RolloutOptions
    from ._sim._strategies import Strategy as Strategy
    from ._sim._strategies import default_strategies as default_strategies
    from ._sim._strategies import landing_compression as landing_compression
    from ._sim._strategies import mark_names as mark_names
    from ._sim._strategies import reason_detail as reason_detail
    from ._sim._strategies import set_mark as set_mark
    from ._studies._cellmap import cellmap as cellmap
    from ._studies._continuation import ArclengthBranch as ArclengthBranch
    from ._studies._continuation import StudyBranch as StudyBranch
    from ._studies._continuation import arclength_continuation as arclength_continuation
    from ._studies._continuation import study_continuation as study_continuation
    from ._studies._design import DesignResult as DesignResult
    from ._studies._design import GradientDesignResult as GradientDesignResult
    from ._studies._design import design_problem as design_problem
    from ._studies._design import gradient_design as gradient_design
    from ._studies._design import nelder_mead as nelder_mead
    from ._studies._mapfiles import CellMapResult as CellMapResult
    from ._studies._record import Record as Record
    from ._studies._report import GaitReport as GaitReport
    from ._studies._report import cellmap_report as cellmap_report
    from ._studies._report import config_report as config_report
    from ._studies._report import step_energy_breakdown as step_energy_breakdown
    from ._studies._report import step_report as step_report
    from ._studies._robustness import RobustnessResult as RobustnessResult
    from ._studies._robustness import robustness as robustness
    from ._studies._section import section_map as section_map
    from ._studies._stepmap import FixedPoint as FixedPoint
    from ._studies._stepmap import NewtonResult as NewtonResult
    from ._studies._stepmap import config_fixed_point as config_fixed_point
    from ._studies._stepmap import refine as refine
    from ._studies._sweep import SweepResult as SweepResult
    from ._studies._sweep import sweep as sweep
    from .walkers import WALKERS as WALKERS
    from .walkers._base import CONTACT_PARAMS as CONTACT_PARAMS
    from .walkers._base import GROUND_PARAMS as GROUND_PARAMS
    from .walkers._base import STRATEGY_KEYS as STRATEGY_KEYS
    from .walkers._base import Param as Param
    from .walkers._base import Walker as Walker
    from .walkers._base import contact_law as contact_law
    from .walkers._base import ground as ground
    from .walkers._base import hip_angle as hip_angle
    from .walkers._base import nonnegative as nonnegative
    from .walkers._base import positive as positive
    from .walkers._base import solve_root as solve_root
    from .walkers._base import strategy_choice as strategy_choice
    from .walkers._load import WalkerError as WalkerError
    from .walkers._load import load_walker as load_walker
