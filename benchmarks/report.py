#!/usr/bin/env python3
"""Tables and figures of docs/performance.md from the benchmark results.

    python benchmarks/report.py                 # full results -> docs/performance.md + docs/figures/
    python benchmarks/report.py --mode quick    # quick results -> benchmarks/results/report_quick.md (+ PNGs)

The generated parts of the document sit between `<!-- bench:NAME -->` and `<!-- /bench:NAME -->`
markers; everything outside the markers (the reading of the results) is left as written.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
from _common import RESULTS, load  # noqa: E402  (benchmarks/ is the script's folder)

LABELS = {"memory": "memory (tol 1e-6)", "memory_tol1e-9": "memory (tol 1e-9)", "modal": "modal",
          "reference": "reference", "pycaputo_PECE": "pycaputo PECE", "pycaputo_Trapezoidal": "pycaputo Trapezoidal"}
STYLE = {"memory": ("C0", "o"), "memory_tol1e-9": ("C9", "s"), "modal": ("C2", "D"), "reference": ("C3", "^"),
         "pycaputo_PECE": ("C1", "v"), "pycaputo_Trapezoidal": ("C5", "P")}
TARGET_ERROR = 1e-6


def fmt_t(t):
    if t is None:
        return "–"
    if t >= 3600:
        return f"{t / 3600:.1f} h"
    if t >= 100:
        return f"{t:.0f} s"
    if t >= 1:
        return f"{t:.2f} s"
    return f"{t * 1e3:.1f} ms" if t >= 1e-3 else f"{t * 1e6:.0f} µs"


def fmt_n(n):
    e = int(math.floor(math.log10(n)))
    m = n / 10 ** e
    return f"1e{e}" if abs(m - 1) < 1e-9 else (f"{m:.0f}e{e}" if abs(m - round(m)) < 1e-9 else f"{m:.1f}e{e}")


# ------------------------------------------------------------------------------ figures
def figures(sol: dict, out_dir: Path, prefix: str) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    probs = sol["problems"]
    fig, axes = plt.subplots(1, len(probs), figsize=(5.2 * len(probs), 4.6), squeeze=False)
    for ax, (pname, entry) in zip(axes[0], probs.items(), strict=True):
        for method, m in entry["methods"].items():
            color, marker = STYLE.get(method, ("k", "x"))
            rows = sorted(m["rows"], key=lambda r: r["n"])
            meas = [r for r in rows if r["measured"]]
            extra = [r for r in rows if not r["measured"]]
            ax.loglog([r["time"] for r in meas], [max(r["error"], 1e-16) for r in meas], color=color,
                      marker=marker, ms=5, lw=1.4, label=LABELS.get(method, method))
            if extra:
                chain = meas[-1:] + extra
                ax.loglog([r["time"] for r in chain], [max(r["error"], 1e-16) for r in chain], color=color,
                          marker=marker, ms=5, lw=1.0, ls="--", mfc="none")
            for r in (rows[0], rows[-1]):
                ax.annotate(f"N={fmt_n(r['n'])}", (r["time"], max(r["error"], 1e-16)), fontsize=6.5,
                            color=color, xytext=(3, 3), textcoords="offset points")
        ax.axhline(TARGET_ERROR, color="0.5", lw=0.8, ls=":")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("relative max error vs exact")
        ax.set_title(f"{pname}: T = {sol['T_end'] * 1e3:g} ms, N = 1e3 … 1e6 steps", fontsize=9)
        ax.grid(True, which="major", lw=0.4, alpha=0.5)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 0.035))
    fig.text(0.5, 0.005, "filled: measured (median of runs); open/dashed: extrapolated (not run: over the time cap)",
             ha="center", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    p = out_dir / f"{prefix}error_vs_time.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    entry = probs.get("train") or next(iter(probs.values()))
    for method, m in entry["methods"].items():
        color, marker = STYLE.get(method, ("k", "x"))
        rows = sorted(m["rows"], key=lambda r: r["n"])
        meas = [r for r in rows if r["measured"]]
        extra = [r for r in rows if not r["measured"]]
        ax.loglog([r["n"] for r in meas], [r["time"] for r in meas], color=color, marker=marker, ms=5,
                  label=LABELS.get(method, method))
        if extra:
            chain = meas[-1:] + extra
            ax.loglog([r["n"] for r in chain], [r["time"] for r in chain], color=color, marker=marker, ms=5,
                      ls="--", mfc="none", lw=1.0)
    ns = [1e3, 1e6]
    ax.loglog(ns, [5e-6 * n for n in ns], color="0.6", lw=0.8, ls=":")
    ax.loglog([1e3, 1e5], [2e-8 * n * n for n in (1e3, 1e5)], color="0.6", lw=0.8, ls="-.")
    ax.text(1.2e5, 0.25, "∝ N", fontsize=7, color="0.4")
    ax.text(1.2e5, 120, "∝ N²", fontsize=7, color="0.4")
    ax.set_xlabel("steps N (T = %g ms)" % (sol["T_end"] * 1e3))
    ax.set_ylabel("wall time (s)")
    ax.set_title("train: wall time versus steps", fontsize=9)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = out_dir / f"{prefix}time_vs_steps.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    return paths


# ------------------------------------------------------------------------------ tables
def machine_table(*results) -> str:
    info = next((r["machine"] for r in results if r), None)
    if not info:
        return "_no results_"
    v = info.get("versions", {})
    loads = []
    for r in results:
        if r:
            a = r["machine"].get("loadavg_start")
            b = r.get("loadavg_end")
            loads.append(f"{a[0]:.1f} → {b[0]:.1f}" if a and b else "?")
    lines = ["| item | value |", "|---|---|",
             f"| CPU | {info.get('cpu', '?')}, {info.get('cores')} cores (shared with other jobs) |",
             f"| memory | {info.get('memory_GB', '?')} GB |",
             f"| OS | {info.get('platform')} |",
             f"| Python | {info.get('python')} |",
             "| packages | " + ", ".join(f"{k} {v[k]}" for k in v if v[k]) + " |",
             f"| BLAS threads | OPENBLAS_NUM_THREADS={info.get('blas_threads')} |",
             f"| git | {info.get('git', '?')} (+ working tree) |",
             f"| 1-min load average (start → end of each script) | {'; '.join(loads)} |"]
    return "\n".join(lines)


def solver_tables(sol: dict) -> str:
    out = []
    for pname, entry in sol["problems"].items():
        methods = list(entry["methods"])
        out.append(f"**{pname}** — {entry['description']}. Cell: wall time / error; "
                   "*italics* = extrapolated, not run.\n")
        out.append("| N | " + " | ".join(LABELS.get(m, m) for m in methods) + " |")
        out.append("|---:|" + "---|" * len(methods))
        ns = sorted({r["n"] for m in methods for r in entry["methods"][m]["rows"]})
        for n in ns:
            cells = []
            for m in methods:
                r = next((r for r in entry["methods"][m]["rows"] if r["n"] == n), None)
                if r is None:
                    cells.append("–")
                    continue
                txt = f"{fmt_t(r['time'])} / {r['error']:.1e}"
                if r["measured"] and len(r.get("times", [])) > 1:
                    txt += f" <sub>({len(r['times'])})</sub>"
                cells.append(txt if r["measured"] else f"*{txt}*")
            out.append(f"| {fmt_n(n)} | " + " | ".join(cells) + " |")
        out.append("")
        out.append("<sub>(k) = median of k runs; runs of more than a few seconds are single.</sub>\n")
    return "\n".join(out)


def at_error_table(sol: dict) -> str:
    lines = ["| problem | method | cheapest run with error ≤ 1e-6 | N | memory (tol 1e-6) is faster by |",
             "|---|---|---:|---:|---:|"]
    for pname, entry in sol["problems"].items():
        mem = entry["methods"].get("memory", {}).get("at_1e-6")
        for m, d in entry["methods"].items():
            a = d.get("at_1e-6")
            if a is None:
                lines.append(f"| {pname} | {LABELS.get(m, m)} | not reached | – | – |")
                continue
            how = "" if a["measured"] else " (extrapolated)"
            how = how or (" (interpolated)" if a["interpolated"] else "")
            speed = f"{a['time'] / mem['time']:.0f}×" if mem and not m.startswith("memory") else "–"
            lines.append(f"| {pname} | {LABELS.get(m, m)} | {fmt_t(a['time'])}{how} | {a['n']:.3g} | {speed} |")
    return "\n".join(lines)


def at_n(entry, method, n):
    return next((r for r in entry["methods"].get(method, {}).get("rows", []) if r["n"] == n), None)


def targets_table(sol, fmu, mem) -> str:
    rows = ["| target | measured | met |", "|---|---|:---:|"]
    if sol:
        sc = sol["scaling"]
        rows.append(f"| memory solver linear in N: `simulate` with 10× the steps ≤ 12× the time "
                    f"({fmt_n(sc['n_small'])} vs {fmt_n(sc['n_large'])} steps) | {sc['ratio']:.2f}× "
                    f"({fmt_t(sc['median_small'])} vs {fmt_t(sc['median_large'])}) | "
                    f"{'yes' if sc['ratio'] <= 12 else 'NO'} |")
        for pname, entry in sol["problems"].items():
            m, r = at_n(entry, "memory", 100000), at_n(entry, "reference", 100000)
            if m and r:
                ratio = r["time"] / m["time"]
                ok = ratio >= 100 and m["error"] <= r["error"]
                rows.append(f"| {pname}: memory ≥ 100× faster than reference at 1e5 steps, equal or better error | "
                            f"{ratio:.0f}× ({fmt_t(m['time'])} vs {fmt_t(r['time'])}"
                            f"{'' if r['measured'] else ', reference extrapolated'}); error {m['error']:.1e} vs "
                            f"{r['error']:.1e} | {'yes' if ok else 'NO'} |")
            mm = entry["methods"].get("memory", {}).get("at_1e-6")
            for pc in ("pycaputo_PECE", "pycaputo_Trapezoidal"):
                a = entry["methods"].get(pc, {}).get("at_1e-6")
                if mm and a:
                    ratio = a["time"] / mm["time"]
                    rows.append(f"| {pname}: memory ≥ 10× faster than {LABELS[pc]} at error 1e-6 | {ratio:.0f}× "
                                f"({fmt_t(mm['time'])} vs {fmt_t(a['time'])}"
                                f"{'' if a['measured'] else ', pycaputo extrapolated'}) | "
                                f"{'yes' if ratio >= 10 else 'NO'} |")
    if fmu:
        c = fmu["step_cost"]
        rows.append(f"| FMU step cost ≤ 1.5× trivial pythonfmu FMU | {c['ratio']:.2f}× "
                    f"({c['median_us']['gear/set+doStep+get']:.1f} vs "
                    f"{c['median_us']['trivial/set+doStep+get']:.1f} µs) | "
                    f"{'yes' if c['ratio'] <= 1.5 else 'NO'} |")
        one = fmu.get("one_second")
        if one:
            t = one["fmu2slave_loop_median_s"]
            sim = one.get("simulate_fmu_median_s")
            extra = f"; fmpy.simulate_fmu {sim:.2f} s" if sim is not None else ""
            worst = max([t] + ([one["simulate_fmu_median_s"]] if "simulate_fmu_median_s" in one else []))
            if one.get("trivial_loop_median_s"):
                extra += f" (trivial FMU, same loop: {one['trivial_loop_median_s']:.2f} s)"
            rows.append(f"| 1 s of Table 1 through fmpy at h = 1e-5 in ≤ 5 s | FMU2Slave loop {t:.2f} s{extra} | "
                        f"{'yes' if worst <= 5 else 'NO'} |")
    if mem:
        for case in ("library", "fmu"):
            r = mem["cases"].get(case)
            if r:
                rows.append(f"| flat memory over {fmt_n(r['steps'])} steps ({case}) | growth {r['growth_MB']:+.1f} MB "
                            f"(RSS {r['rss_after_setup_MB']:.0f} → {r['rss_max_sample_MB']:.0f} MB, "
                            f"peak {r['peak_rss_MB']:.0f} MB) | {'yes' if r['growth_MB'] < 5 else 'NO'} |")
    return "\n".join(rows)


def scaling_table(sol) -> str:
    sc = sol["scaling"]
    lines = ["| run | median wall time | per step | runs |", "|---|---:|---:|---:|",
             f"| `simulate`, memory, {fmt_n(sc['n_small'])} steps of 1 µs | {fmt_t(sc['median_small'])} | "
             f"{sc['per_step_us_small']:.1f} µs | {len(sc['times_small'])} |",
             f"| `simulate`, memory, {fmt_n(sc['n_large'])} steps of 1 µs | {fmt_t(sc['median_large'])} | "
             f"{sc['per_step_us_large']:.1f} µs | {len(sc['times_large'])} |",
             f"| ratio (target ≤ 12) | **{sc['ratio']:.2f}** | | |", "",
             "Memory solver, time per step over the N grid (train, from the table above):", "",
             "| N | " + " | ".join(fmt_n(r["n"]) for r in sol["problems"]["train"]["methods"]["memory"]["rows"]) + " |",
             "|---|" + "---:|" * len(sol["problems"]["train"]["methods"]["memory"]["rows"]),
             "| µs per step | " + " | ".join(f"{r['time'] / r['n'] * 1e6:.1f}" for r in
                                             sol["problems"]["train"]["methods"]["memory"]["rows"]) + " |"]
    return "\n".join(lines)


def fmu_tables(fmu) -> str:
    c = fmu["step_cost"]
    m = c["median_us"]
    lines = [f"Blocks of {c['block']} calls, {c['rounds']} interleaved rounds, median µs per call "
             f"(h = {fmu['h']:g} s, memory solver, Table 1, balanced load).", "",
             "| call | GearTransmission.fmu | trivial pythonfmu FMU | ratio |", "|---|---:|---:|---:|"]
    for kind in ("set+doStep+get", "doStep", "setReal(3)", "getReal(10)"):
        g, t = m[f"gear/{kind}"], m[f"trivial/{kind}"]
        lines.append(f"| {kind} | {g:.1f} | {t:.1f} | {g / t:.2f} |")
    lines.append(f"| library `MemoryStepper.step` alone | {m['library/stepper.step']:.1f} | | |")
    lines.append("")
    lines.append(f"Ratio of the medians {c['ratio']:.2f}; median of the per-round ratios "
                 f"{c['ratio_median_of_rounds']:.2f}.")
    one = fmu.get("one_second")
    if one:
        lines += ["", "| 1 s of Table 1 at h = 1e-5 s (1e5 communication steps) | wall time | runs |",
                  "|---|---:|---:|",
                  f"| FMU2Slave loop (instantiate, init, 1e5 × setReal/doStep/getReal, outputs kept) | "
                  f"{one['fmu2slave_loop_median_s']:.2f} s | {len(one['fmu2slave_loop_s'])} |"]
        if one.get("trivial_loop_median_s"):
            lines.append(f"| the same loop over the trivial FMU (bridge floor, interleaved) | "
                         f"{one['trivial_loop_median_s']:.2f} s | {len(one['trivial_loop_s'])} |")
        if "simulate_fmu_median_s" in one:
            lines.append(f"| `fmpy.simulate_fmu(stop_time=1, step_size=1e-5, output_interval=1e-5)` | "
                         f"{one['simulate_fmu_median_s']:.2f} s | {len(one['simulate_fmu_s'])} |")
        if one.get("loadavg"):
            lines.append(f"\n1-min load average when the 1 s runs ended: {one['loadavg'][0]:.1f} (2 cores).")
    return "\n".join(lines)


def memory_table(mem) -> str:
    lines = [f"{fmt_n(mem['steps'])} steps of h = {mem['h']:g} s, each case in a fresh process, RSS sampled 10 times.",
             "",
             "| case | RSS after set-up | largest sample | growth | peak RSS (ru_maxrss) | wall time |",
             "|---|---:|---:|---:|---:|---:|"]
    names = {"library": "library `MemoryStepper.step`", "fmu": "GearTransmission.fmu via FMU2Slave",
             "simulate": "`simulate` (keeps its result arrays)"}
    for case, r in mem["cases"].items():
        lines.append(f"| {names.get(case, case)} | {r['rss_after_setup_MB']:.1f} MB | "
                     f"{r['rss_max_sample_MB']:.1f} MB | {r['growth_MB']:+.1f} MB | {r['peak_rss_MB']:.1f} MB | "
                     f"{r['wall_s']:.1f} s |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ document
SKELETON = """# Performance

Generated sections are refreshed by `make bench` (`benchmarks/run_all.py`).

## Machine
<!-- bench:machine -->
<!-- /bench:machine -->

## Targets
<!-- bench:targets -->
<!-- /bench:targets -->

## Error versus wall time
<!-- bench:figures -->
<!-- /bench:figures -->
<!-- bench:solvers -->
<!-- /bench:solvers -->

## Time to reach 1e-6
<!-- bench:at_error -->
<!-- /bench:at_error -->

## Linear scaling
<!-- bench:scaling -->
<!-- /bench:scaling -->

## FMU
<!-- bench:fmu -->
<!-- /bench:fmu -->

## Step sizes
<!-- bench:steps -->
<!-- /bench:steps -->

## Memory
<!-- bench:memory -->
<!-- /bench:memory -->
"""


def steps_table(steps) -> str:
    """The memory solver's step at a fixed and at a new step size, and simulate's cost per step."""
    st, sim = steps["stepper"], steps["simulate"]
    return "\n".join([
        "| case | µs per step | ratio |",
        "|---|---|---|",
        f"| `MemoryStepper.step`, fixed h = 10 µs | {st['fixed_step_us']:.1f} | 1 |",
        f"| `MemoryStepper.step`, a new h every step | {st['new_h_step_us']:.1f} | {st['new_h_ratio']:.2f} "
        f"(rounds {min(st['new_h_ratio_per_round']):.2f} … {max(st['new_h_ratio_per_round']):.2f}) |",
        f"| `MemoryStepper.step`, fixed h, torques as a list (the FMUs' call) | {st['fixed_list_step_us']:.1f} | 1 |",
        f"| `MemoryStepper.step`, an importer's h = t_(k+1) − t_k ({st['importer_h_values']} values), torques "
        f"as a list | {st['importer_h_step_us']:.1f} | {st['importer_h_ratio']:.2f} |",
        *([f"| `simulate`, {sim['steps']:,} steps (the default, no energy outputs) | "
           f"{sim['per_step_us_no_energy']:.2f} | |"] if "per_step_us_no_energy" in sim else []),
        f"| `simulate`, {sim['steps']:,} steps, energy=True | {sim['per_step_us']:.2f} | |",
        "",
        f"Modal form: {st['modal']} (balanced eigenvector condition {st['modal_condition']:.3g}); "
        f"{st['rounds']} alternating rounds of {st['block']} steps, medians.",
    ]) + "\n"


def fill(doc: str, name: str, body: str) -> str:
    pat = re.compile(rf"(<!-- bench:{name} -->\n)(.*?)(<!-- /bench:{name} -->)", re.S)
    if not pat.search(doc):
        return doc
    return pat.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(3), doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=("full", "quick", "smoke"), default="full")
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder with the JSON results")
    ap.add_argument("--doc", type=Path, default=None,
                    help="document to fill (default: docs/performance.md for full, else <results>/report_<mode>.md)")
    ap.add_argument("--figures", type=Path, default=None,
                    help="folder for the PNGs (default: docs/figures for full, else <results>)")
    args = ap.parse_args(argv)
    suffix = "" if args.mode == "full" else f"_{args.mode}"
    sol = load(f"solvers{suffix}", args.results)
    fmu = load(f"fmu{suffix}", args.results)
    mem = load(f"memory{suffix}", args.results)
    steps = load(f"steps{suffix}", args.results)
    doc_path = args.doc or (ROOT / "docs" / "performance.md" if args.mode == "full"
                            else args.results / f"report_{args.mode}.md")
    fig_dir = args.figures or (ROOT / "docs" / "figures" if args.mode == "full" else args.results)
    doc = doc_path.read_text(encoding="utf-8") if doc_path.exists() else SKELETON
    doc = fill(doc, "machine", machine_table(sol, fmu, mem))
    doc = fill(doc, "targets", targets_table(sol, fmu, mem))
    if sol:
        pngs = figures(sol, fig_dir, "performance_")
        rel = [Path(__import__("os").path.relpath(p, doc_path.parent)).as_posix() for p in pngs]
        doc = fill(doc, "figures", f"![error versus wall time]({rel[0]})\n\n![wall time versus steps]({rel[1]})\n")
        doc = fill(doc, "solvers", solver_tables(sol))
        doc = fill(doc, "at_error", at_error_table(sol))
        doc = fill(doc, "scaling", scaling_table(sol))
    if fmu:
        doc = fill(doc, "fmu", fmu_tables(fmu))
    if mem:
        doc = fill(doc, "memory", memory_table(mem))
    if steps:
        doc = fill(doc, "steps", steps_table(steps))
    doc_path.parent.mkdir(parents=True, exist_ok=True)
    doc_path.write_text(doc, encoding="utf-8")
    print(f"report: wrote {doc_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
