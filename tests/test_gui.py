"""render_mode="human": PyBullet's GUI window (needs an X server, e.g. ``xvfb-run -a``)."""

from __future__ import annotations

import copy
import pickle
import time

import gymnasium
import numpy as np
import pytest

import swarm_env  # noqa: F401  (registers the envs)
from swarm_env.robots.world import display_available

pytestmark = pytest.mark.skipif(
    not display_available(),
    reason="no X server reachable (DISPLAY unset or its socket missing): run the suite under "
    "`xvfb-run -a` (Debian package xvfb; .ci/run does this)",
)


@pytest.mark.slow
def test_human_mode_opens_the_gui_steps_in_real_time_and_refuses_copies():
    env = gymnasium.make("EnergeticSwarm-v0", render_mode="human")
    try:
        base = env.unwrapped
        assert "human" in base.metadata["render_modes"]
        env.reset(seed=0)
        assert base.loop.world.gui
        t0 = time.perf_counter()
        for _ in range(30):
            obs, _, terminated, _, info = env.step(np.zeros(4, np.float32))
            assert np.isfinite(obs).all() and not terminated
        elapsed = time.perf_counter() - t0
        assert elapsed >= 0.9 * 30 / 60  # paced to the control rate (real time)
        assert env.render() is None  # Gymnasium's human-mode convention
        with pytest.raises(TypeError, match="one GUI window"):
            copy.deepcopy(base)
        with pytest.raises(TypeError, match="one GUI window"):
            pickle.dumps(base)
    finally:
        env.close()
    assert base.client_id is None
