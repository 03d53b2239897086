"""Shared helpers of the test suite: the test policies and their fixture, the short faulty
scenario, and the tolerances of the physics checks with their reasons.

The test policies (a gravity-compensated PD, a positive-feedback one that diverges, one that
raises) let the judge's tests run without the controllers of ``agents``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import agents
import puma_env
from puma_env import make_model
from puma_env.envs.observation import split_observation
from puma_env.episodes.scenario import PlantLimits
from puma_env.plant.faults import BiasFault
from puma_env.plant.pinocchio_model import AKB_LINKS

# Closed form against the link table (docs/physics.md, "Where the two models agree").
KIN_TOL = 1e-15  # m, m/rad: the same DH lengths in both, so round-off only (README: 1e-15)
G_TOL = 0.05  # N m: the closed form's coarsest gravity constant, g1 = -37.2, is +-0.05
G1_TOL = 1e-12  # N m: joint 1's axis is vertical, gravity does no work on it
LINK1_IZZ = AKB_LINKS[0][5][2]  # kg m^2: counted on top of I1 by the link table, so M11 only
M_TOL = np.array([  # kg m^2, per entry; M11 is one-sided, [0, LINK1_IZZ]
    [LINK1_IZZ, 5e-3, 5e-4],  # M12: I4 = 0.69 is +-5e-3; M13: I8 = -0.134 is +-5e-4
    [5e-3, 0.044, 0.044],  # lower block: the two sources' motors, Jm G^2 - Im, 0.044 on joint 2
    [5e-4, 0.044, 0.044],
])

#: kg m^2 per rad/s: C's entries are derivatives of M's, trigonometric polynomials of low
#: degree, so they may differ by M's bound per rad/s; entries touching joint 1 by that of M11.
C_TOL = np.full((3, 3), M_TOL[1, 1])
C_TOL[0, :] = C_TOL[:, 0] = M_TOL[0, 0]

# Energy of the unforced arm (docs/physics.md, "Energy").
RK4_ORDER = (3.8, 4.2)  # log2 of the drift ratio when dt halves: fourth order, 4 +- 5 %


def rk4_energy_bound(max_rate: float, dt: float) -> float:
    """The relative energy drift RK4 may leave over a run of about 1 s: its global error scale
    (omega dt)^4, with omega the fastest joint rate of the motion (rad/s) as the motion's
    frequency. A model error (a wrong C or G) breaks conservation at O(1), far above it."""
    return (max_rate * dt) ** 4


ONSET = 0.25  # s, the bias fault's onset in SHORT
SHORT = puma_env.paper().replace(name="short", duration=0.5, t_final=2.0,
                                  faults=(BiasFault(joint=1, onset=ONSET, magnitude=150.0),))


class PD:
    """Gravity-compensated PD: tracks the short scenario with errors of a few mrad."""

    name = "test-pd"

    def __init__(self, limits: PlantLimits | None = None, model=None, kp: float = 2000.0,
                 kd: float = 100.0):
        self.model = model or make_model()
        self.kp, self.kd = kp, kd
        self.dt = (limits or PlantLimits()).dt

    def reset(self) -> None:
        pass

    def act(self, obs):
        p = split_observation(obs)
        return self.model.gravity(p.q) + self.kp * p.error + self.kd * p.error_rate

    def config(self):
        return {"name": self.name, "dt": self.dt, "gains": {"kp": self.kp, "kd": self.kd}}


class Unstable(PD):
    """Positive feedback on the error: drives the arm away until the env declares divergence."""

    name = "test-unstable"

    def act(self, obs):
        p = split_observation(obs)
        return -(self.kp * p.error + self.kd * p.error_rate)


class Raising(PD):
    """Raises on its 100th command."""

    name = "test-raising"

    def reset(self) -> None:
        self.calls = 0

    def act(self, obs):
        self.calls += 1
        if self.calls == 100:
            raise RuntimeError("gain table exhausted")
        return super().act(obs)


TEST_POLICIES = {"test-pd": PD, "test-unstable": Unstable, "test-raising": Raising}


@pytest.fixture
def test_policies(monkeypatch):
    """Register the test policies with agents.registry.make for one test (worker processes fork it)."""
    for name, factory in TEST_POLICIES.items():
        monkeypatch.setitem(agents.registry._REGISTRY, name, factory)
    return list(TEST_POLICIES)


@pytest.fixture
def own_registry(monkeypatch):
    """Controllers and plugins registered during one test are forgotten after it (a plugin
    file's ``register`` would otherwise join the default rows of every later test)."""
    monkeypatch.setattr(agents.registry, "_REGISTRY", dict(agents.registry._REGISTRY))
    monkeypatch.setattr(agents.registry, "_PLUGINS", set(agents.registry._PLUGINS))
    monkeypatch.setattr(agents.registry, "_PLUGIN_OF", dict(agents.registry._PLUGIN_OF))
    monkeypatch.setattr(agents.registry, "_PLUGIN_FILES", dict(agents.registry._PLUGIN_FILES))


# numba's cache, warmed once before the xdist workers start. Each worker process otherwise
# compiles every kernel into the empty cache of a fresh checkout (25-40 s of CPU each, paid
# once per worker). The controller process runs these warm-ups first, in child processes
# side by side (two cores): the kernels this machine's tests run (the code path of
# ``puma-eval``'s own warm-up, :func:`evaluate.cli.eval_compile.compile_kernels`: every
# controller, with and without every detector, on the vector env), and the same for the
# numba target of the held-out machine of tests/test_provenance.py (a second cache entry per
# kernel, which that test's child process would otherwise compile). Workers then load from the
# cache; a warm-up that fails only costs the time the workers would have spent anyway.
WARM_UP = """
import agents, puma_env
from agents.detectors import registry as detectors
from evaluate.cli.eval_compile import compile_kernels
from evaluate.studies.montecarlo import sample_scenarios
controllers = agents.available()
study = [(puma_env.paper(), 0)]
compile_kernels(study, controllers, {}, None)
compile_kernels(study, controllers, {}, None,
                detectors={c: tuple(detectors.available()) for c in controllers})
sample_scenarios(0, 2)  # the feasibility check of randomized scenarios
"""


def _warm_up_environments() -> list[dict[str, str]]:
    """The environments of the warm-ups: this machine's, and the numba settings of the
    emulated machine of tests/test_provenance.py."""
    from evaluate.studies.machine_spread import HELD_OUT

    numba_settings = {k: v for k, v in HELD_OUT.env.items() if k.startswith("NUMBA_")}
    return [dict(os.environ)] + ([{**os.environ, **numba_settings}] if numba_settings else [])


def pytest_collection_modifyitems(config, items):
    """The slow tests first (a stable sort: the rest keep their order): the workers start on
    the longest ones and fill the end with short ones, instead of one worker finishing a
    half-minute test alone while the other idles."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_setupnodes(config, specs):
    """In the xdist controller, before any worker starts: warm numba's on-disk cache once.
    Not called without xdist, where the one test process compiles each kernel once anyway."""
    from puma_env.plant.jit import NUMBA_AVAILABLE

    if not NUMBA_AVAILABLE or len(specs) < 2:
        return
    started = time.perf_counter()
    root = Path(__file__).resolve().parents[1]
    children = [subprocess.Popen([sys.executable, "-c", WARM_UP], cwd=root, env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                for env in _warm_up_environments()]
    failed = [err for child in children
              for err in [child.communicate()[1]] if child.returncode != 0]
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        note = (f"numba's cache warmed for the workers in {time.perf_counter() - started:.0f} s"
                if not failed else "numba's cache warm-up failed (the workers compile "
                "instead):\n" + "\n".join(err.strip().splitlines()[-1] for err in failed if err))
        reporter.write_line(note)
