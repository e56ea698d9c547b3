"""What the tests of the pages share: a strict MkDocs build, and the project's site built by it once per
worker, with the settings of ``make docs``."""
import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT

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
    """The project's site, built once for the tests that read it."""
    site_dir = tmp_path_factory.mktemp("docs") / "site"
    result = build(os.path.join(ROOT, "mkdocs.yml"), site_dir)
    assert result.returncode == 0, result.stderr
    return site_dir
