"""A short training run written to a folder as the training command writes it (progress.csv and the event
file), and the event files read back: for the tests of what a run leaves."""
import glob
import os

from agents.trainer import Trainer
from blocs.tf1 import tf1
from experiments.runs.logger import ProgressCsv, TensorBoardWriter


def train_into(run_dir, config):
    with Trainer(config) as trainer:
        agent = trainer.agent
        writers = [ProgressCsv(os.path.join(run_dir, "progress.csv")),
                   TensorBoardWriter(run_dir, agent.graph, config.markdown_table())]
        rows = trainer.train(callbacks=writers)
        for w in writers:
            w.close()
    return rows


def read_events(run_dir):
    (path,) = glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))
    events = list(tf1.train.summary_iterator(path))
    tags = {}
    graph_def = None
    for event in events:
        if event.HasField("graph_def"):
            graph_def = tf1.GraphDef.FromString(event.graph_def)
        for value in event.summary.value:
            tags.setdefault(value.tag, []).append((event.step, value))
    return graph_def, tags


def read_events_steps(run_dir, tag):
    """The steps at which ``tag`` was logged, over every event file of the run (a resumed run has several)."""
    steps = []
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        for event in tf1.train.summary_iterator(path):
            steps += [event.step for value in event.summary.value if value.tag == tag]
    return steps
