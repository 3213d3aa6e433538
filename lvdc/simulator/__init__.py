"""The SA-203 flight simulator: truth (earth, vehicle, sensors) and the LVDC flight program.

>>> from lvdc.simulator import simulate, default_scenario
>>> result = simulate(default_scenario(), orbits=0)          # doctest: +SKIP
>>> round(result.summary["insertion"]["velocity_m_s"], 1)    # doctest: +SKIP
7792.1
"""

from lvdc.simulator.run import SimulationResult, simulate, write_run
from lvdc.simulator.scenario import Scenario, default_scenario, load_scenario

__all__ = ["Scenario", "SimulationResult", "default_scenario", "load_scenario", "simulate",
           "write_run"]
