"""Batch mode: many bags processed offline at once (issue 14 item 4), on Ray or serially in-process.

settings.py      what every task needs (replay options of a bag, verification method)
cluster.py       where tasks run: in this process, a local Ray, or the Ray cluster at RAY_ADDRESS
sessions.py      per bag: the in-process replay reduced to keyframes, descriptors and the bag's loops
retrieval.py     cross-bag candidates by place recognition
verification.py  the encode and verify tasks
merge.py         one pose graph over all bags
run.py           run_batch: the stages in order, timings, summary.json
"""

from predator_ros.batch.run import BatchResult, run_batch
from predator_ros.batch.settings import BatchSettings

__all__ = ["BatchResult", "BatchSettings", "run_batch"]
