"""Summary ops in scope ``summaries``, one per metric of :mod:`blocs.metrics`, and the config as a text table.

``tf.compat.v1.summary.scalar`` prefixes the tag with the enclosing name scope; the raw summary ops take
the tag as given, so the tags are exactly the names listed here whatever the scope.
"""
from __future__ import annotations

from typing import NamedTuple

from tensorboard.plugins.text import summary as text_plugin

from blocs.metrics import BATCH_METRICS
from blocs.tf1 import tf, tf1


class Summaries(NamedTuple):
    fed: dict
    """{Metric: float32 scalar placeholder} for the numbers computed in Python."""
    scalars: tf.Tensor
    """Serialized Summary with every scalar tag."""
    histograms: tf.Tensor
    """Serialized Summary with the policy variables, the sampled actions and the weights."""


def build_summaries(graph_metrics: dict, fed_metrics: tuple, variables: list, actions: tf.Tensor,
                    weights: tf.Tensor, mask: tf.Tensor, histograms: dict | None = None) -> Summaries:
    """One scalar summary per metric under its tag: the graph's ``graph_metrics`` ({Metric: tensor}), then a
    placeholder for each of :data:`blocs.metrics.BATCH_METRICS` and ``fed_metrics``. Histograms of the policy
    variables and of the actions and weights on the real steps, plus ``histograms`` ({tag: tensor})."""
    fed_metrics = BATCH_METRICS + tuple(fed_metrics)
    tags = [m.tag for m in fed_metrics] + [m.tag for m in graph_metrics]
    assert len(set(tags)) == len(tags), f"duplicate summary tags in {tags}"
    with tf1.name_scope("summaries"):
        fed = {m: tf1.placeholder(tf.float32, [], name=m.tag.replace("/", "_")) for m in fed_metrics}
        values = {**fed, **graph_metrics}
        scalar_ops = [tf.raw_ops.ScalarSummary(tags=m.tag, values=value, name=m.tag.replace("/", "_"))
                      for m, value in values.items()]
        real = mask > 0
        histogram_values = {"policy/" + v.op.name.split("/", 1)[1]: v for v in variables}
        histogram_values["actions/sampled"] = tf.boolean_mask(actions, real, name="real_actions")
        histogram_values["weights/q_values"] = tf.boolean_mask(weights, real, name="real_weights")
        histogram_values.update(histograms or {})
        hist_ops = [tf.raw_ops.HistogramSummary(tag=tag, values=value, name=tag.replace("/", "_"))
                    for tag, value in histogram_values.items()]
        return Summaries(fed=fed, scalars=tf.raw_ops.MergeSummary(inputs=scalar_ops, name="scalars"),
                         histograms=tf.raw_ops.MergeSummary(inputs=hist_ops, name="histograms"))


def python_scalars(values: dict) -> bytes:
    """A serialized Summary of scalars computed in Python, tags exactly as given (for tools outside a graph)."""
    return tf1.Summary(value=[tf1.Summary.Value(tag=tag, simple_value=float(value))
                              for tag, value in values.items()]).SerializeToString()


def text_summary(tag: str, markdown: str) -> bytes:
    """A serialized text Summary (TensorBoard's Text tab renders the markdown), written once per run."""
    return text_plugin.text_pb(tag, markdown).SerializeToString()
