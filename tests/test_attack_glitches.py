"""One sensor glitch: a single in-bounds spike of one observation entry (an angle, a rate, the
reference's acceleration) must not poison a law with internal state (integrals, adaptation,
an observer). In closed loop the spike is a real torque kick for one step; after it every law
is back to its clean run's torque (docs/controllers.md, "A one-step sensor glitch", where the
open-loop replay that seemed to show DOB keeping the glitch for good is explained)."""

from __future__ import annotations

import numpy as np
import pytest

import agents
import puma_env
from evaluate.running.episode import run_episode
from puma_env import PumaFaultyEnv

#: The laws that carry state from step to step: integral actions, AFT2FTSMC's adaptation,
#: DOB's observer (NFTSMC and CTC are stateless, kept as the contrast).
LAWS = ("pid", "pid_smc", "aft2ftsmc", "dob", "nftsmc", "ctc")
#: Observation entry and spike: q1 + 4 pi, q1' + 50 rad/s, q_d1'' + 1000 rad/s^2.
SPIKES = {"angle": (0, 4 * np.pi), "rate": (3, 50.0), "reference-acceleration": (12, 1000.0)}
GLITCH_STEP = 5
SCENARIO = puma_env.nominal().replace(name="glitched", duration=0.45)


class Glitch:
    """A policy that sees one observation spiked: entry ``index`` += ``size`` at step 5."""

    def __init__(self, policy, index: int, size: float):
        self.policy, self.index, self.size = policy, index, size
        self.name = policy.name

    def reset(self) -> None:
        self.step = 0
        self.policy.reset()

    def act(self, obs):
        obs = np.array(obs, dtype=float)
        if self.step == GLITCH_STEP:
            obs[self.index] += self.size
        self.step += 1
        return self.policy.act(obs)


@pytest.mark.parametrize("spike", SPIKES)
@pytest.mark.parametrize("law", LAWS)
def test_a_law_forgets_a_one_step_glitch_in_closed_loop(law, spike):
    """After 0.4 s the torque is within 1 % of the kick of the clean run's, and closer than
    at 0.1 s (measured, DOB and the rate spike, the slowest: 17 N m at 0.1 s, 0.44 N m at
    0.4 s of a 400 N m kick; every other pair under 4 and 0.14 N m). A law that does not read
    the spiked entry is not kicked at all."""
    index, size = SPIKES[spike]
    clean = run_episode(PumaFaultyEnv(SCENARIO), agents.make(law), seed=0).torque_command
    spiked = run_episode(PumaFaultyEnv(SCENARIO), Glitch(agents.make(law), index, size),
                         seed=0).torque_command
    gap = np.abs(spiked - clean).max(axis=1)
    np.testing.assert_array_equal(gap[:GLITCH_STEP], 0.0)
    kick = gap[GLITCH_STEP:GLITCH_STEP + 3].max()
    if kick == 0.0:  # the law does not read this entry (PID, AFT2FTSMC: no q_d'')
        assert gap.max() == 0.0
        return
    assert kick > 300.0  # the glitch reached the drive
    assert gap[405] < 0.01 * kick and gap[449] < gap[105]
