"""The documentation: the site builds strictly (broken links, anchors and references fail), and README.md
stays the short front door whose links all lead somewhere."""
import os
import re
import subprocess
import sys

import yaml

from tests.helpers import ROOT

ENV = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}


def build(config_file, site_dir):
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config_file),
                           "--site-dir", str(site_dir)], cwd=os.path.dirname(str(config_file)),
                          capture_output=True, text=True, timeout=300, env=ENV)


def test_the_site_builds_strictly(tmp_path):
    result = build(os.path.join(ROOT, "mkdocs.yml"), tmp_path / "site")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    # The API reference was rendered from the docstrings, not left as a bare directive.
    api = (tmp_path / "site" / "api" / "index.html").read_text(encoding="utf-8")
    assert "reward_to_go" in api and ":::" not in api


def test_a_broken_anchor_fails_the_build(tmp_path):
    """The project's validation settings turn a link to a missing anchor or page into a failed build."""
    with open(os.path.join(ROOT, "mkdocs.yml"), encoding="utf-8") as f:
        config = yaml.safe_load(f)
    config.pop("not_in_nav", None)
    config["plugins"] = ["search"]
    config["nav"] = ["index.md", "other.md"]
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "other.md").write_text("# Other\n\n## A section\n", encoding="utf-8")
    config_file = tmp_path / "mkdocs.yml"

    (docs / "index.md").write_text("# Home\n\n[fine](other.md#a-section)\n", encoding="utf-8")
    config_file.write_text(yaml.safe_dump(config), encoding="utf-8")
    assert build(config_file, tmp_path / "site").returncode == 0

    (docs / "index.md").write_text("# Home\n\n[broken](other.md#no-such-section)\n", encoding="utf-8")
    result = build(config_file, tmp_path / "site")
    assert result.returncode != 0 and "no-such-section" in result.stderr

    (docs / "index.md").write_text("# Home\n\n[missing](missing.md)\n", encoding="utf-8")
    result = build(config_file, tmp_path / "site")
    assert result.returncode != 0 and "missing.md" in result.stderr


def test_readme_is_the_front_door():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    assert len(text.splitlines()) <= 250
    assert "source .venv/bin/activate" in text
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert local, "README links to no page"
    for target in local:
        assert os.path.exists(os.path.join(ROOT, target)), f"README links to {target}, which does not exist"


def test_screenshots_without_chromium_is_one_line(tmp_path):
    """The screenshot tool is for developers with a Chromium; without one it says so and writes nothing."""
    from tests.helpers import assert_usage_error, run_module

    env = {**os.environ, "PATH": str(tmp_path)}
    result = run_module("experiments.screenshots", "--out", str(tmp_path / "images"), env=env)
    assert_usage_error(result, "no Chromium found on the PATH")
    assert not (tmp_path / "images").exists()
