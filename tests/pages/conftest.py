"""What the tests of the pages share: a strict MkDocs build, and the project's site built by it once in the
whole test run, with the settings of ``make docs``."""
import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT, made_once

ENV = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}


def build(config_file, site_dir):
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config_file),
                           "--site-dir", str(site_dir)], cwd=os.path.dirname(str(config_file)),
                          capture_output=True, text=True, timeout=300, env=ENV)


@pytest.fixture
def mkdocs_build():
    """The strict build, as a function of a config file and a site folder (a test's own small site)."""
    return build


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    """The project's site, built once in the whole test run for the tests that read it (under pytest-xdist the
    workers share the build, see :func:`tests.helpers.made_once`): do not change it (copy it with
    ``shutil.copytree``)."""
    def make(folder):
        result = build(os.path.join(ROOT, "mkdocs.yml"), folder / "site")
        assert result.returncode == 0, result.stderr

    folder, _ = made_once(tmp_path_factory, "docs-site", make)
    return folder / "site"
