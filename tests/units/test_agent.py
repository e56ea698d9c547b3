"""The agent end to end in-process: event file contents, progress rows, determinism, save/restore."""
import os

import numpy as np
import pytest

from agents.trainer import Trainer
from blocs.metrics import PROGRESS_COLUMNS, SCALAR_TAGS
from blocs.tf1 import tf1
from tests.event_files import read_events, train_into

TIMING = {"seconds", "time_sampling", "time_weights", "time_update"}


def test_event_file_holds_graph_and_every_tag(tmp_path, small_config):
    rows = train_into(str(tmp_path), small_config)
    graph_def, tags = read_events(str(tmp_path))
    assert graph_def is not None
    nodes = {node.name for node in graph_def.node}
    for name in ("inputs/obs", "inputs/act", "inputs/q_values", "inputs/mask", "policy/dense_0/kernel",
                 "sample_action/action", "loss/pseudo_loss", "optimizer/train_op"):
        assert name in nodes, name
    for tag in SCALAR_TAGS:
        steps = [step for step, _ in tags[tag]]
        assert steps == [0, 1, 2], (tag, steps)
    for tag in ("policy/dense_0/kernel", "policy/out/bias", "actions/sampled", "weights/q_values"):
        assert tags[tag][0][1].HasField("histo"), tag
    assert "config" in tags
    text = tags["config"][0][1].tensor.string_val[0].decode()
    assert "| lr |" in text and "| hidden_sizes | `[8]` |" in text
    # The Python-side numbers are the batch's.
    averages = [v.simple_value for _, v in tags["returns/average"]]
    np.testing.assert_allclose(averages, [r["return_mean"] for r in rows], rtol=1e-6)
    counts = [v.simple_value for _, v in tags["episodes/count"]]
    assert counts == [r["trajectories"] for r in rows]


def test_progress_rows_are_consistent(tmp_path, small_config):
    rows = train_into(str(tmp_path), small_config)
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    assert lines[0].split(",") == list(PROGRESS_COLUMNS)
    assert len(lines) == 1 + small_config.epochs
    assert [r["epoch"] for r in rows] == [0, 1, 2]
    assert np.all(np.diff([r["seconds"] for r in rows]) > 0)
    steps = [r["batch_steps"] for r in rows]
    assert all(s >= small_config.batch_size for s in steps)
    assert [r["env_steps"] for r in rows] == list(np.cumsum(steps))
    for r in rows:
        assert r["return_min"] <= r["return_mean"] <= r["return_max"]
        assert r["length_mean"] == r["return_mean"]  # CartPole pays 1 per step
        assert r["batch_steps"] == pytest.approx(r["length_mean"] * r["trajectories"])


def deterministic_part(path):
    lines = open(path).read().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h not in TIMING]
    return [[line.split(",")[i] for i in keep] for line in lines[1:]]


def test_same_seed_same_numbers_different_seed_differs(tmp_path, small_config):
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        os.makedirs(tmp_path / name)
        train_into(str(tmp_path / name), small_config.replace(seed=seed))
    a, b, c = (deterministic_part(tmp_path / n / "progress.csv") for n in "abc")
    assert a == b
    assert a != c


def test_save_restore_gives_identical_probabilities(tmp_path, small_config):
    obs = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    with Trainer(small_config) as trainer:
        agent = trainer.agent
        trainer.train(epochs=2)
        before = agent.action_probabilities(obs)
        path = agent.save(str(tmp_path / "ckpt" / "last"))
    with Trainer(small_config.replace(seed=99)) as fresh_trainer:
        fresh = fresh_trainer.agent
        assert not np.allclose(fresh.action_probabilities(obs), before)
        fresh.restore(path)
        np.testing.assert_array_equal(fresh.action_probabilities(obs), before)


def test_a_given_session_is_used(small_config):
    graph = tf1.Graph()
    session = tf1.Session(graph=graph)
    trainer = Trainer(small_config, session=session)
    assert trainer.agent.session is session and trainer.agent.graph is graph
    trainer.train(epochs=1)
    trainer.close()
