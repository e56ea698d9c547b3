"""The console scripts as a learner runs them: the installed ``reinforce-<tool>`` beside this interpreter, from
a folder of the learner's own, and the modules such a folder holds."""
import os
import subprocess
import sys
import textwrap

import pytest

from experiments.cli import tools


MY_RETURNS = textwrap.dedent('''
    """A learner's answer to the returns exercise, in a module of their own folder."""
    import numpy as np


    def returns(rew, mask, gamma):
        q = np.zeros(rew.shape)
        running = np.zeros(rew.shape[0])
        for t in range(rew.shape[1] - 1, -1, -1):
            running = rew[:, t] * mask[:, t] + gamma * running
            q[:, t] = running * mask[:, t]
        return q
''')


MY_ENV = textwrap.dedent('''
    """A user's env package: a short CartPole registered under an id of its own."""
    from gymnasium.envs.registration import register

    register(id="MyEnv-v0", entry_point="gymnasium.envs.classic_control:CartPoleEnv", max_episode_steps=30)
''')


def installed_script(tool: str) -> str:
    """The console script pip installed beside this interpreter (``.venv/bin/reinforce-<tool>``)."""
    path = os.path.join(os.path.dirname(sys.executable), tools.script(tool))
    if not os.access(path, os.X_OK):
        pytest.skip(f"{tools.script(tool)} is not installed beside {sys.executable} (pip install -e .)")
    return path


def run_script(tool: str, *args, cwd, timeout=300, env=None):
    return subprocess.run([installed_script(tool), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)
