"""A two-node Ray cluster on loopback for the tests: ``python -m tests.ray_cluster``.

Starts a head and one added node (1 CPU each, every server on 127.0.0.1, no dashboard) with Ray's own
``ray.cluster_utils.Cluster``, prints one JSON line (the head's address and the node ids), then obeys
commands on stdin: ``remove-worker`` stops the added node at once (as a lost machine), end of input (or
``stop``) shuts the cluster down.
"""
import json
import os
import sys

os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # before Ray is imported: the nodes take 127.0.0.1
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

from ray.cluster_utils import Cluster  # noqa: E402


def main() -> None:
    node = dict(num_cpus=1, include_dashboard=False, node_ip_address="127.0.0.1")
    cluster = Cluster(initialize_head=True, head_node_args=node)
    try:
        worker = cluster.add_node(**node)
        cluster.wait_for_nodes()
        print(json.dumps({"address": cluster.address, "head": cluster.head_node.node_id,
                          "worker": worker.node_id}), flush=True)
        for line in sys.stdin:
            command = line.strip()
            if command == "remove-worker":
                cluster.remove_node(worker, allow_graceful=False)
                print(json.dumps({"removed": worker.node_id}), flush=True)
            elif command == "stop":
                break
    finally:
        cluster.shutdown()


if __name__ == "__main__":
    main()
