#!/usr/bin/env python3
"""A 64-run sweep of 10 ms runs on a 2-worker Dask LocalCluster against the same runs in one process
(and, in the full mode, the same in batches of 8 runs per Dask task, and with 100 ms runs).

    python benchmarks/bench_sweep.py [--quick | --smoke] [--workers 2] [--scheduler ADDRESS] [--out DIR]

The runs: α_1 × cα_1 on an 8 × 8 grid (each run builds its own fractional kernel, as in a real study),
t_end = 10 ms at h = 1e-5 (1000 steps), tau_in = 100 N·m, the memory solver. Serial (`workers=0`)
and Dask sweeps alternate, `repeats` times each, on one cluster started once (its start-up time is
reported separately; one client connection serves all sweeps); figures are medians. Reported:

- speed-up = serial wall time / Dask wall time of the whole sweep (cluster already up), of the
  medians and of the best times (the best repeat is the one least disturbed by other jobs);
- Dask overhead per run = (workers × Dask wall time − Σ run times on the workers) / runs: the
  worker-seconds not spent inside the runs (scheduling, serialisation, idle tail), per run;
- whether the Dask table equals the serial one bit for bit (it must);
- the parallel capacity before and after: W × (CPU probe alone) / (probe on all W workers at once),
  i.e. how many cores the workers really got, the speed-up an ideal scheduler would reach.

Results: benchmarks/results/sweep[_quick|_smoke].json; docs/performance.md ("Parameter sweeps on Dask").
"""
from __future__ import annotations

import argparse
import statistics
import time

import _common as C


def _burn(n: int = 3_000_000) -> float:
    """Seconds of a pure-Python loop (a CPU probe)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def parallel_capacity(client) -> float:
    """Cores' worth of CPU the workers get together: W × (probe alone in this process) / (mean probe
    time when all W workers run it at once). W on an idle machine; less when other jobs hold cores."""
    alone = min(_burn() for _ in range(2))
    together = client.run(_burn)
    return len(together) * alone / statistics.mean(together.values())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="1 repeat")
    g.add_argument("--smoke", action="store_true", help="4 runs of 1 ms, 1 repeat (tests)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default=None, help="use a running scheduler instead of starting a cluster")
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    args = ap.parse_args(argv)

    import numpy as np
    import pandas as pd

    import fracgear
    side, repeats = (2, 1) if args.smoke else (8, 1 if args.quick else 5)
    # (t_end, runs per Dask task): the case (10 ms runs, one per task) and, in the full mode,
    # the same in batches of 8 and 10 times longer runs
    cases_spec = ((1e-3, 1),) if args.smoke else ((1e-2, 1),) if args.quick else ((1e-2, 1), (1e-2, 8), (1e-1, 1))
    runs = side * side

    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = None
    if args.scheduler is None:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0")
        address = cluster.scheduler_address
    else:
        address = args.scheduler
    start_s = time.perf_counter() - t0
    client = Client(address)
    n_workers = len(client.scheduler_info()["workers"])
    med = statistics.median
    cases = []
    try:
        fracgear.sweep({"alpha_1": [0.5]}, t_end=1e-4, scheduler=client)   # warm the workers' imports
        capacity = [parallel_capacity(client)]
        for t_end, batch in cases_spec:
            spec = dict(grid={"alpha_1": np.linspace(0.2, 0.9, side), "c_alpha_1": np.linspace(1e6, 4e6, side)},
                        t_end=t_end, step=1e-5, tau_in=100.0)
            serial_s, dask_s, busy_s, run_serial, run_dask = [], [], [], [], []
            identical = True
            for _ in range(repeats):
                t, serial = C.timed(fracgear.sweep, **spec, workers=0)
                serial_s.append(t)
                run_serial.append(serial["wall_time"].median())
                t, dask = C.timed(fracgear.sweep, **spec, scheduler=client, batch=batch)
                dask_s.append(t)
                busy_s.append(dask["wall_time"].sum())
                run_dask.append(dask["wall_time"].median())
                assert (serial["error"] == "").all() and (dask["error"] == "").all()
                try:
                    pd.testing.assert_frame_equal(serial.drop(columns="wall_time"), dask.drop(columns="wall_time"),
                                                  check_exact=True)
                except AssertionError:
                    identical = False
            cases.append({"t_end_s": t_end, "batch": batch, "serial_s": serial_s, "dask_s": dask_s,
                          "dask_busy_s": busy_s,
                          "run_median_serial_s": med(run_serial), "run_median_dask_s": med(run_dask),
                          "speedup": med(serial_s) / med(dask_s), "speedup_best": min(serial_s) / min(dask_s),
                          "overhead_per_run_s": (n_workers * med(dask_s) - med(busy_s)) / runs,
                          "identical": identical})
        capacity.append(parallel_capacity(client))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

    data = {"machine": C.machine_info(), "runs": runs, "step_s": 1e-5, "workers": n_workers, "repeats": repeats,
            "cluster_start_s": start_s, "parallel_capacity": capacity, "cases": cases}
    name = "sweep" + ("_smoke" if args.smoke else "_quick" if args.quick else "")
    path = C.save(name, data, args.out)
    C.log(f"{runs} runs, Dask: {n_workers} workers (cluster start {start_s:.1f} s, not included), "
          f"median of {repeats}, load average at start {data['machine'].get('loadavg_start')}, parallel capacity "
          f"of the workers {capacity[0]:.2f} → {capacity[1]:.2f} cores (ideal speed-up)\n"
          "| run length (simulated) | runs per task | sweep, one process | sweep, Dask | speed-up (best of "
          f"{repeats}) | median run, one process | median run, Dask | Dask overhead per run | identical |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        C.log(f"| {1e3 * c['t_end_s']:g} ms | {c['batch']} | {med(c['serial_s']):.2f} s | {med(c['dask_s']):.2f} s "
              f"| {c['speedup']:.2f} ({c['speedup_best']:.2f}) | {1e3 * c['run_median_serial_s']:.1f} ms "
              f"| {1e3 * c['run_median_dask_s']:.1f} ms "
              f"| {1e3 * c['overhead_per_run_s']:.1f} ms | {'yes' if c['identical'] else 'NO'} |")
    C.log(f"wrote {path}")
    return 0 if all(c["identical"] for c in cases) else 1


if __name__ == "__main__":
    raise SystemExit(main())
