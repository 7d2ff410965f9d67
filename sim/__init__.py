"""TreadSim: Pacejka's tread-element brush model with the paper's pressure and wear extensions.

Steady state (docs/model.md 2.2-2.9), presets as TOML data (docs/model.md 2.10, 2.11), the paper's
assessment (docs/model.md 3), and quasi-static driving scenarios. Pure numpy; only sim.cli touches
files. Sign convention: TreadSim's (docs/model.md 0), alpha > 0 gives Fy > 0 and Mz < 0; scenario
outputs are ISO 8855.
"""

from tiremu.sim.errors import ConvergenceError, ParameterError
from tiremu.sim.model import NodeState, SteadyState, solve
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.presets import Preset, load_preset, preset_names
from tiremu.sim.pressure import PressureShape
from tiremu.sim.sweep import Case, Sweep, cases_of, run_sweep

__all__ = [
    "Case",
    "ConvergenceError",
    "ModelOptions",
    "NodeState",
    "ParameterError",
    "Preset",
    "PressureShape",
    "SteadyState",
    "Sweep",
    "TireParams",
    "cases_of",
    "load_preset",
    "preset_names",
    "run_sweep",
    "solve",
]
