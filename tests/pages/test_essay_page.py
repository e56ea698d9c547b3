"""The pages that put the essay next to the code: their pictures of graph scopes, and how they are cut out."""
import os
import re

import pytest
from PIL import Image

from experiments import screenshots
from tests.helpers import ROOT, assert_usage_error, run_module

PAGES = [os.path.join(ROOT, "docs", name) for name in ("essay.md", "essay-baselines.md")]
"""The essay in code, in two pages: the gradient step by step, then baselines and the silent errors."""


def essay_text():
    text = ""
    for page in PAGES:
        with open(page, encoding="utf-8") as f:
            text += f.read()
    return text
MAX_PICTURE_BYTES = 200_000


def node(graph_def, name, op, *inputs):
    new = graph_def.node.add()
    new.name, new.op = name, op
    new.input.extend(inputs)
    return new


def test_a_scope_is_drawn_opened_with_what_feeds_it():
    from tensorflow.core.framework import graph_pb2

    graph_def = graph_pb2.GraphDef()
    node(graph_def, "inputs/x", "Placeholder")
    node(graph_def, "inputs/unused", "Placeholder")
    node(graph_def, "other/y", "Const")
    node(graph_def, "loss/b", "Split", "inputs/x")
    node(graph_def, "loss/a", "Mul", "inputs/x", "loss/b:1", "^other/y")
    node(graph_def, "lossy/q", "Identity", "loss/a")  # shares the prefix "loss" but not the scope "loss/"
    node(graph_def, "far/z", "Identity", "loss/a")

    small = screenshots.scope_graph_def(graph_def, "loss")
    nodes = {n.name: n for n in small.node}
    assert set(nodes) == {"a", "b", "inputs/x", "other/y"}
    assert list(nodes["a"].input) == ["inputs/x", "b:1", "^other/y"]
    assert list(nodes["b"].input) == ["inputs/x"]
    assert nodes["inputs/x"].op == "Placeholder" and not nodes["other/y"].input


def test_a_missing_scope_or_a_name_clash_stops_the_tool():
    from tensorflow.core.framework import graph_pb2

    graph_def = graph_pb2.GraphDef()
    node(graph_def, "x", "Placeholder")
    node(graph_def, "loss/x", "Identity", "x")  # would become "x", the name of the op that feeds it
    with pytest.raises(SystemExit, match="same name"):
        screenshots.scope_graph_def(graph_def, "loss")
    with pytest.raises(SystemExit, match="no scope 'policy'"):
        screenshots.scope_graph_def(graph_def, "policy")


def test_the_page_shows_every_scope_the_tool_draws_and_the_pictures_are_small():
    text = essay_text()
    pictured = dict(re.findall(r"\(images/graph-(\w+)\.png\)\{ width=\"(\d+)\" \}", text))
    assert sorted(pictured) == sorted(screenshots.SCOPES), "every picture with its width, every scope pictured"
    for scope, width in pictured.items():
        path = os.path.join(ROOT, "docs", "images", f"graph-{scope}.png")
        with Image.open(path) as picture:
            assert picture.format == "PNG", path
            # Drawn at SCOPE_SCALE device pixels per CSS pixel, shown at its CSS size.
            assert int(width) == picture.width // screenshots.SCOPE_SCALE, (path, width, picture.width)
        assert os.path.getsize(path) < MAX_PICTURE_BYTES, path
        assert f"scope `{scope}`" in text, f"the page never names the scope {scope!r} it pictures"


def test_every_picture_of_a_scope_opens_at_full_size_on_click():
    text = essay_text()
    linked = re.findall(r'\[!\[[^\]]*\]\(images/graph-(\w+)\.png\)\{ width="\d+" \}\]\(images/graph-(\w+)\.png\)'
                        r'\{ \.full-size', text)
    assert sorted(inner for inner, outer in linked if inner == outer) == sorted(screenshots.SCOPES)


@pytest.mark.parametrize("scope", list(screenshots.SCOPES))
def test_every_drawn_scope_is_in_the_graph_its_config_builds(small_config, scope):
    from agents.reinforce import ReinforceAgent
    from blocs.envs import make_vector_env

    env = make_vector_env(small_config.env_id, 1)
    agent = ReinforceAgent(small_config.replace(**screenshots.SCOPES[scope]), env.single_observation_space,
                           env.single_action_space)
    try:
        small = screenshots.scope_graph_def(agent.graph.as_graph_def(), scope)
    finally:
        agent.close()
        env.close()
    assert not any(n.name.startswith(scope + "/") for n in small.node)
    assert any("/" not in n.name for n in small.node)


def test_an_unknown_scope_is_refused_before_looking_for_a_browser(tmp_path):
    env = {**os.environ, "PATH": str(tmp_path)}
    result = run_module("experiments.screenshots", "--scopes", "loss,nope", "--out", str(tmp_path / "images"),
                        env=env)
    assert_usage_error(result, "unknown scope nope")
    result = run_module("experiments.screenshots", "--scopes", "all", "--run", str(tmp_path),
                        "--out", str(tmp_path / "images"), env=env)
    assert_usage_error(result, "takes no --run")
    assert not (tmp_path / "images").exists()
