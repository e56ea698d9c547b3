"""The ``tf.compat.v1`` namespace every graph bloc uses, imported once with TF's start-up chatter quietened.

The policies here are tiny, so TF runs on the CPU: a GPU would only add transfer latency to every
``sess.run``. ``CUDA_VISIBLE_DEVICES`` and ``TF_ENABLE_ONEDNN_OPTS`` are only defaulted; set them yourself
to override.
"""
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "-1")

import tensorflow as _tf  # noqa: E402

tf1 = _tf.compat.v1
tf = _tf
