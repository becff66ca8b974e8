"""A simulated two-node Ray cluster on this machine, for tests/launch/test_ray_two_nodes.py.

    python tests/launch/two_node_cluster.py HEAD_CPUS WORKER_CPUS

Starts a head node and one worker node (`ray.cluster_utils.Cluster`: separate raylets, one GCS), both on
127.0.0.1, with the token and auth mode of its environment; prints one JSON line (the GCS address, both node
ids, the worker node's raylet pid) and keeps the cluster up until its stdin closes.
"""

from __future__ import annotations

import json
import sys

from ray._private import ray_constants
from ray.cluster_utils import Cluster


def main() -> None:
    head_cpus, worker_cpus = int(sys.argv[1]), int(sys.argv[2])
    loopback = {"node_ip_address": "127.0.0.1"}
    # The node-failure detection docs/cluster.md recommends: a raylet silent for 3 checks 1 s apart is dead.
    detection = {"health_check_period_ms": 1000, "health_check_failure_threshold": 3}
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": head_cpus, "include_dashboard": False,
                                                             "_system_config": detection, **loopback})  # fmt: skip
    worker = cluster.add_node(num_cpus=worker_cpus, **loopback)
    cluster.wait_for_nodes()
    raylet = worker.all_processes[ray_constants.PROCESS_TYPE_RAYLET][0].process.pid
    info = {"address": cluster.address, "head_node": cluster.head_node.node_id, "worker_node": worker.node_id,
            "worker_raylet": raylet}  # fmt: skip
    print(json.dumps(info), flush=True)
    sys.stdin.read()
    cluster.shutdown()


if __name__ == "__main__":
    main()
