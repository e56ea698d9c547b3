"""The ``tf.compat.v1`` namespace every graph bloc uses, imported once with TF's start-up chatter quietened.

The policies here are tiny, so TF runs on the CPU: a GPU would only add transfer latency to every
``sess.run``. ``CUDA_VISIBLE_DEVICES`` and ``TF_ENABLE_ONEDNN_OPTS`` are only defaulted; set them yourself
to override. TensorFlow's C++ start-up lines (CUDA probing, CPU features), which some versions print
whatever ``TF_CPP_MIN_LOG_LEVEL`` says, are dropped while it imports; set ``TF_CPP_MIN_LOG_LEVEL=0`` to
see them.
"""
import os
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "-1")


def _import_tensorflow():
    try:
        quiet = int(os.environ["TF_CPP_MIN_LOG_LEVEL"]) >= 2
    except ValueError:
        quiet = True
    if not quiet:
        import tensorflow
        return tensorflow
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import tensorflow
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return tensorflow


tf = _import_tensorflow()
tf1 = tf.compat.v1

# After the quiet import above; blocs.callables uses it.
from tensorflow.core.protobuf import config_pb2  # noqa: E402, F401
