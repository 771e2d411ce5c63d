"""The client of a population keeps nothing per run (issue 17): the bookkeeping of 4,000 runs
(the benchmark's stand-in mode: the real population, task stream, worker function and
dataset, with workers that run no co-simulation) leaves the client's number of gc-tracked
objects flat against the number of tasks."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_population.py"


@pytest.mark.slow
def test_the_client_keeps_no_object_per_task(fmus_built):
    runs, per_driver = 4000, 4
    # parts of 200 rows: the first part (pyarrow's writer loaded: about 1,300 objects and 9 MB
    # once) is written before the first mark, at 400 runs
    done = subprocess.run([sys.executable, str(BENCH), "--stand-in", "--runs", str(runs), "--marks", "10",
                           "--batch-rows", "200", "--json"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    marks = json.loads(done.stdout.strip().splitlines()[-1])["marks"]
    at = sorted((int(k), v["objects"]) for k, v in marks.items() if int(k) >= runs // 10)
    assert [k for k, _ in at] == [runs * j // 10 for j in range(1, 11)]
    tasks = np.array([k for k, _ in at]) / per_driver  # one task per driver
    objects = np.array([v for _, v in at], dtype=float)
    slope = np.polyfit(tasks, objects, 1)[0]
    # Dask's logs of the messages sent (client -> scheduler, scheduler -> workers: 1,000 each by
    # default) kept about 13 objects a task (a slope of 12.9 measured); a client that keeps none
    # has a slope of 0 +- 0.4 from run to run (the marks fall between chunks at random), so the
    # bound, 2, catches any two objects kept per task.
    assert slope < 2, f"{slope:.2f} gc-tracked objects more per task: {at}"
