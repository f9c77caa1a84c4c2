"""Distributed generation on a local Ray instance (2 CPUs): start scripts/ray_generate.py, kill
it (driver, Ray's own processes and the contactforge workers, with SIGKILL) once some shards are
written, rerun it, and require shards byte-identical to a single-machine run's.

    python tests/ray_kill_rerun.py RECIPE REFERENCE_RUN_DIR WORK_DIR --binary target/release/contactforge
"""

import argparse
import fcntl
import glob
import os
import signal
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def shards(run_dir):
    return sorted(glob.glob(os.path.join(run_dir, "shards", "shard-*.mcap")))


def generate(recipe, out, binary):
    cmd = [sys.executable, os.path.join(REPO, "scripts", "ray_generate.py"), recipe, "--out", out, "--workers", "2", "--num-cpus", "2", "--binary", binary]
    # A session of its own, so one killpg reaches Ray's processes and their children too.
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


def wait_unlocked(out, timeout=60):
    """Every slice lock can be taken: no contactforge worker of the killed run is left."""
    deadline = time.time() + timeout
    for path in glob.glob(os.path.join(out, ".lock*")):
        with open(path, "a") as f:
            while True:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    fcntl.flock(f, fcntl.LOCK_UN)
                    break
                except BlockingIOError:
                    if time.time() > deadline:
                        sys.exit(f"{path} is still held {timeout} s after the kill: a worker survived")
                    time.sleep(0.2)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("recipe")
    p.add_argument("reference")
    p.add_argument("work")
    p.add_argument("--binary", required=True)
    args = p.parse_args()
    want = shards(args.reference)
    assert len(want) >= 4, f"the reference run has {len(want)} shards; the test needs several per worker"
    out = os.path.join(args.work, "ray")

    first = generate(args.recipe, out, args.binary)
    start = time.time()
    while len(shards(out)) < 1:
        if first.poll() is not None:
            sys.exit("the Ray run ended before any shard was written:\n" + first.stdout.read())
        if time.time() - start > 300:
            sys.exit("no shard written within 300 s")
        time.sleep(0.05)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    wait_unlocked(out)
    written = len(shards(out))
    print(f"killed the Ray run with {written} of {len(want)} shards written")
    if written >= len(want):
        sys.exit("the kill came after every shard was written; the recipe is too small for this test")

    second = generate(args.recipe, out, args.binary)
    log, _ = second.communicate(timeout=900)
    print(log)
    if second.returncode != 0:
        sys.exit(f"the rerun failed with {second.returncode}")
    if "already written" not in log:
        sys.exit("the rerun did not skip the shards the killed run had written")

    got = shards(out)
    names = lambda paths: [os.path.basename(x) for x in paths]
    if names(got) != names(want):
        sys.exit(f"shard files differ: {names(got)} vs {names(want)}")
    for a, b in zip(got, want):
        if open(a, "rb").read() != open(b, "rb").read():
            sys.exit(f"{os.path.basename(a)} differs between the killed-and-rerun Ray run and the single-machine run")
    leftovers = [f for f in os.listdir(os.path.join(out, "shards")) if ".tmp-" in f]
    print(f"{len(got)} shards byte-identical to the single-machine run ({len(leftovers)} temporary files of the killed writes left, never read)")


if __name__ == "__main__":
    main()
