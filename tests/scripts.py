"""The console scripts as a learner runs them: the installed ``reinforce-<tool>`` beside this interpreter, from
a folder of the learner's own, and the modules such a folder holds."""
import inspect
import os
import subprocess
import sys
import textwrap

import pytest

from experiments.cli import tools
from tests import exercise_solutions


MY_RETURNS = ('"""A learner\'s answer to the returns exercise, in a module of their own folder."""\n'
              "import numpy as np\n\n\n" + inspect.getsource(exercise_solutions.returns))
"""The right returns of tests/exercise_solutions.py, as a module of the learner's folder."""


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
