"""The building blocks beneath the public API, in one namespace.

`jaxwalk` itself holds what users need; this module gathers the pieces below
it that extensions (a new walker, a new strategy) and the package's own tests
build on: the contact kinematics, the strategies' phase codes and event logic,
the step map's helpers, the config's tables. Unlike the public names, these may
change between versions; unlike the underscore modules they come from, their
home here does not move when the package's files do.

`import jaxwalk.internal as jwi` imports nothing heavy: each name is loaded on
first use.
"""

from __future__ import annotations

from ._lazy import attach

# name -> the module that defines it
_WHERE = {
    # set-up
    "share_programs_across_devices": "_setup",
    "use_cpu_compiler_options": "_setup",
    "use_cpu_threads": "_setup",
    # physics
    "Kinematics": "_physics._dynamics",
    "actuator_angles": "_physics._dynamics",
    "actuator_torques": "_physics._dynamics",
    "contact_state": "_physics._dynamics",
    "foot_max": "_physics._dynamics",
    "foot_sums": "_physics._dynamics",
    "stop_elastic": "_physics._dynamics",
    "stop_state": "_physics._dynamics",
    "materialize": "_physics._linalg",
    "cholesky_solve": "_physics._linalg",
    "BACK_SUBSTITUTION_KEPT_FROM": "_physics._linalg",
    "Newton": "_physics._newton",
    "NewtonCode": "_physics._newton",
    "newton": "_physics._newton",
    "newton_jacobian": "_physics._newton",
    "newton_pass": "_physics._newton",
    "newton_start": "_physics._newton",
    # simulation
    "cached_jit": "_sim._programs",
    "call_key": "_sim._programs",
    "powers": "_sim._energy",
    "source_names": "_sim._energy",
    "Unrolled": "_sim._solvers",
    "StageLoop": "_sim._solvers",
    "DSLF": "_sim._strategies",
    "DSRF": "_sim._strategies",
    "LFS": "_sim._strategies",
    "RFS": "_sim._strategies",
    "Events": "_sim._strategies",
    "StepInfo": "_sim._strategies",
    "cycle_stats": "_sim._strategies",
    "footfall_lead": "_sim._strategies",
    "footfall_phase": "_sim._strategies",
    "initial_switches": "_sim._strategies",
    "bearing_feet": "_sim._strategies",
    "TOUCH_DEPTH": "_sim._strategies",
    "periodicity_test": "_sim._strategies",
    "KneeLock": "_sim._actuation",
    "observe": "_sim._rollout",
    "init_state": "_sim._rollout",
    "finalize": "_sim._rollout",
    # walkers
    "CONTACT_PARAMS": "walkers._base",
    "GROUND_PARAMS": "walkers._base",
    "contact_law": "walkers._base",
    "ground": "walkers._base",
    "solve_root": "walkers._base",
    "lock_equilibrium": "walkers._kneed",
    "COMPASS_CASES": "walkers._compass:CASES",  # the study's Table III
    # configs
    "OPTION_FIELDS": "_config",
    "OPTION_KEYS": "_config",
    "config_from_dict": "_config",
    "parse_grid": "_config",
    "read_toml": "_config",
    # studies
    "grid_states": "_studies._cellgrid",
    "grid_points": "_studies._cellgrid",
    "start_program": "_studies._cellgrid",
    "run_cells": "_studies._schedule",
    "block_sizes": "_studies._schedule",
    "pick_block": "_studies._schedule",
    "BLOCK_OVERHEAD_LANES": "_studies._schedule",
    "EarlyDecision": "_studies._early",
    "RunChunks": "_studies._schedule",
    "stderr_progress": "_studies._progress",
    "block_models": "_studies._robustness",
    "stone_holds": "_studies._robustness",
    "FixedPoints": "_studies._stepmap",
    "Gait": "_studies._section",
    "cellmap_fixed_points": "_studies._stepmap",
    "mirror_permutation": "_studies._section",
    "floquet_multipliers": "_studies._floquet",
    "unstable_count": "_studies._floquet",
    "stability_verdict": "_studies._floquet",
    "branch_event": "_studies._continuation:_event",
    "step_options": "_studies._section",
    "config_step_options": "_studies._section",
    "locate": "_sim._events",
    "foot_event_values": "_sim._events",
    "event_floors": "_sim._events",
    "held_loaded": "_sim._events",
    "walk_to_gait": "_studies._section",
    "left_footfall": "_studies._section",
    "section_step": "_studies._section",
    "ParametricMap": "_studies._section",
    "bordered_pass": "_studies._section",
    "newton_correct": "_studies._corrector",
    "first_fixed_point": "_studies._corrector",
    "NOISE_MAX": "_studies._corrector",
    "length_exponent": "_studies._sweep",
    "sweep_points": "_studies._sweep",
    "check_memory": "_studies._cellgrid",
    # results folders and files
    "RunFolder": "_runs._folder",
    "config_hash": "_runs._folder",
    "write_npz": "_io",
    "check_xla_flags": "_setup",
    # the command line's text
    "print_branch": "_cli._text",
    "print_cellmap": "_cli._text",
    "print_multipliers": "_cli._text",
    "print_sweep": "_cli._text",
    "format_report": "_studies._report",
}

__all__ = sorted(_WHERE)

__getattr__, __dir__ = attach(__name__, _WHERE)
