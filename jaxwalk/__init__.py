"""jaxwalk: periodic gaits of planar walking machines with force-based contact."""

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
from ._rollout import RolloutResult as RolloutResult
from ._rollout import Trajectory as Trajectory
from ._rollout import rollout as rollout
from ._rollout import simulate as simulate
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
from .walkers import WALKERS as WALKERS

__version__ = "0.1.0"
