#!/usr/bin/env python3
"""Run a contactforge recipe on a Ray cluster: one task per slice `--shard i/n`, with retries.

    scripts/ray_generate.py manifests/demo.toml --out /shared/runs/demo --workers 8
    scripts/ray_generate.py manifests/manifm-200k.toml --address auto --workers 64 --threads 2

Every task runs `contactforge run RECIPE --out OUT --shard i/n`, which writes the shards k with
k % n == i. A shard is a function of the recipe, the code version and its own objects only, so
the result is byte-identical to a single-machine `contactforge run`, whatever n is. A shard
already written is skipped: a task that Ray retries (a failed command, a lost node) or a rerun
of this script after it was killed only does the missing work.

OUT must be one folder every node can write (a shared file system). Without one, give each
node its own OUT and gather `OUT/shards/*.mcap` afterwards: the file names do not collide.
Without --address this starts a local Ray instance (`--num-cpus`, default all cores).
"""

import argparse
import os
import shutil
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def default_binary():
    built = os.path.join(REPO, "target", "release", "contactforge")
    return built if os.path.exists(built) else (shutil.which("contactforge") or built)


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recipe", help="recipe TOML (e.g. manifests/demo.toml)")
    p.add_argument("--out", required=True, help="run directory, shared by all nodes")
    p.add_argument("--workers", type=int, default=0, help="number of slices n (default: cluster CPUs / --threads)")
    p.add_argument("--threads", type=int, default=1, help="threads (and Ray CPUs) per task (default 1)")
    p.add_argument("--address", default=os.environ.get("RAY_ADDRESS"), help="Ray cluster address ('auto' joins a running cluster); default: start a local one")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--retries", type=int, default=3, help="times Ray retries a failed task (default 3)")
    p.add_argument("--binary", default=default_binary(), help="contactforge executable on every node (default: target/release/contactforge)")
    return p.parse_args()


def main():
    args = parse_args()
    try:
        import ray
    except ImportError:
        sys.exit("ray is not installed: run scripts/setup.sh (requirements.txt pins it) or pip install ray")
    if not os.path.exists(args.binary):
        sys.exit(f"{args.binary}: no contactforge executable (build it with `cargo build --release` or pass --binary)")
    recipe, out, binary = os.path.abspath(args.recipe), os.path.abspath(args.out), os.path.abspath(args.binary)

    if args.address:
        ray.init(address=args.address, log_to_driver=False)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    workers = args.workers or max(1, int(ray.cluster_resources().get("CPU", 1)) // args.threads)

    @ray.remote(num_cpus=args.threads, max_retries=args.retries, retry_exceptions=True)
    def generate(index, count):
        cmd = [binary, "run", recipe, "--out", out, "--shard", f"{index}/{count}", "--threads", str(args.threads)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            # Raising makes Ray retry the task; the shards it finished are kept and skipped.
            tail = "\n".join(done.stderr.strip().splitlines()[-5:])
            raise RuntimeError(f"slice {index}/{count} exited with {done.returncode}:\n{tail}")
        return index, done.stdout.strip().splitlines()[-1] if done.stdout.strip() else ""

    print(f"{workers} slices of {os.path.basename(recipe)} on Ray ({int(ray.cluster_resources().get('CPU', 0))} CPUs), into {out}", flush=True)
    start = time.time()
    pending = [generate.remote(i, workers) for i in range(workers)]
    finished, failures = 0, []
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        try:
            index, line = ray.get(ready[0])
            finished += 1
            elapsed = time.time() - start
            eta = elapsed / finished * (workers - finished)
            print(f"[{finished}/{workers}] slice {index}/{workers}: {line}  (elapsed {elapsed:.0f} s, ETA {eta:.0f} s)", flush=True)
        except Exception as e:  # a task that failed every retry
            failures.append(str(e))
            print(f"FAILED after {args.retries} retries: {e}", file=sys.stderr, flush=True)
    ray.shutdown()
    status = subprocess.run([binary, "status", out], capture_output=True, text=True)
    print(status.stdout.strip())
    if failures:
        sys.exit(f"{len(failures)} of {workers} slices failed; rerun the same command to retry only the missing shards")


if __name__ == "__main__":
    main()
