"""Run an `amber eval robust` campaign on a Ray cluster and merge it into the CLI's files.

Every trial is `amber.RobustCampaign(...).row(seed, i, controller)`: a pure function of the spec,
the campaign seed, the trial and the controller, giving the trials.csv row the CLI writes for it.
The trials run as Ray tasks (one campaign object per worker process); the rows are written in the
CLI's order with the campaign.json the CLI would write, and `amber eval merge` turns them into the
trials.csv, summary.json, success.svg and failures.svg of one `amber eval robust` run with the
same arguments.

    target/venv/bin/python examples/ray_campaign.py --trials 100 --workers 2 --out out/ray
    # the same as: amber eval robust --trials 100 --out out/robust   (same files)

Without --address a local Ray cluster of --workers CPUs is started (and stopped at the end); with
--address it joins a running one (`ray start --head` on one machine, `ray start --address ...`
on the others; every node needs this package installed and the repository at the same path, for
the gait library and the MJCF).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import time
from typing import List, Optional, Sequence

import amber

ROOT = pathlib.Path(__file__).resolve().parents[1]

def run_campaign(
    out: pathlib.Path,
    trials: int,
    controllers: Sequence[str],
    seed: int = 1,
    duration: Optional[float] = None,
    spec: Optional[str] = None,
    gait: str = "gaits/amber3m.json",
    mjcf: Optional[str] = None,
    workers: int = 2,
    address: Optional[str] = None,
    amber_bin: Optional[str] = None,
    gallery: int = 8,
) -> pathlib.Path:
    """Run the campaign on Ray and write the CLI's files into `out`; returns out/trials.csv.

    `spec` is the text of a spec file (JSON) or None for the defaults; paths are relative to the
    working directory, as for the CLI (run it from the repository root)."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address)
        else:
            # Ray starts its workers at nice 15; a local campaign's workers are the job itself.
            os.environ.setdefault("RAY_worker_niceness", "0")
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        # One trial per task, one CPU each. The task's closure travels by value; its `cache`
        # lives once per worker process (Ray keeps the function there), so that each worker
        # loads the gait library and the MJCF once.
        cache: dict = {}

        @ray.remote(num_cpus=1)
        def trial(i: int, controller: str) -> str:
            if "campaign" not in cache:
                cache["campaign"] = amber.RobustCampaign(spec, gait=gait, duration=duration, mjcf=mjcf)
            return cache["campaign"].row(seed, i, controller)

        # Here too: the header and campaign.json, and a bad spec or path fails before any task.
        campaign = amber.RobustCampaign(spec, gait=gait, duration=duration, mjcf=mjcf)
        jobs = [(i, c) for i in range(trials) for c in controllers]
        t0 = time.time()
        futures = [trial.remote(i, c) for i, c in jobs]
        rows: List[str] = []
        for k, f in enumerate(futures):
            rows.append(ray.get(f))
            print(f"\r{k + 1}/{len(jobs)} trials, {time.time() - t0:.0f} s", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
    finally:
        if started_here:
            ray.shutdown()
    # The rows in the CLI's order (trial, then the controllers as given), as one shard of the
    # whole campaign, then the CLI's merge for the summary and the plots.
    parts = out / "ray"
    parts.mkdir(parents=True, exist_ok=True)
    (parts / "campaign.json").write_text(campaign.identity_json(seed))
    (parts / "trials.csv").write_text(campaign.header() + "\n" + "".join(r + "\n" for r in rows))
    exe = amber_bin or shutil.which("amber") or str(ROOT / "target" / "release" / "amber")
    subprocess.run(
        [exe, "eval", "merge", str(parts / "trials.csv"), "-o", str(out), "--gallery", str(gallery)], check=True
    )
    return out / "trials.csv"


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--controllers", default=",".join(amber.RobustCampaign.default_controllers()))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=None, help="trial duration, s (default: the spec's, 30)")
    p.add_argument("--spec", type=pathlib.Path, default=None, help="campaign spec (JSON)")
    p.add_argument("--gait", default="gaits/amber3m.json")
    p.add_argument("--mjcf", default=None)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="CPUs of the local Ray cluster")
    p.add_argument("--address", default=None, help="join this Ray cluster instead of starting one")
    p.add_argument("--amber", default=None, help="the amber CLI for the merge (default: on PATH, else target/release/amber)")
    p.add_argument("--gallery", type=int, default=8)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/ray"))
    a = p.parse_args(argv)
    if a.trials < 1 or a.workers < 1:
        p.error("--trials and --workers must be >= 1")
    spec = a.spec.read_text() if a.spec else None
    try:
        csv = run_campaign(
            a.out, a.trials, [c for c in a.controllers.split(",") if c], a.seed, a.duration, spec, a.gait, a.mjcf,
            a.workers, a.address, a.amber, a.gallery,
        )
    except amber.AmberError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {csv} and the summary and plots beside it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
