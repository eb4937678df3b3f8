#!/usr/bin/env python3
"""Writes the reproduction report (docs/results.md) from the runs and analyses of
scripts/reproduce: for each figure of the paper, our figure next to what the paper reports.

Usage (called by scripts/reproduce): reproduce_report.py ROOT INPUTS REPORT FIGS
  ROOT    results/reproduce (runs in ROOT/sN/, analyses in ROOT/analysis/<name>/)
  INPUTS  inputs or inputs/quick
  REPORT  the markdown file to write
  FIGS    the directory the figures are copied to (beside REPORT)
Standard library only.
"""
import csv
import datetime
import json
import os
import shutil
import subprocess
import sys

root, inputs, report, figs = sys.argv[1:5]
samples = ["s1", "s2", "s3", "s4", "s5", "s6", "s7"]
method = {"s1": "CD", "s2": "CD", "s3": "CD", "s4": "MD", "s5": "MD", "s6": "MD", "s7": "MD"}
what = {
    "s1": "dry spheres, isotropic 100 Pa",
    "s2": "dry spheres, triaxial from S1",
    "s3": "dry polyhedra, isotropic 100 Pa",
    "s4": "dry spheres, isotropic \"0 Pa\"",
    "s5": "dry spheres, isotropic 100 Pa",
    "s6": "wet spheres, unconfined (pm = 0)",
    "s7": "wet spheres, isotropic 100 Pa",
}

paper_n = {s: ("20,000" if method[s] == "CD" else "8,000") for s in samples}
# why an input does not exist yet (none left: every sample has its input)
unlanded = {}


def load(name):
    p = os.path.join(root, "analysis", name, "summary.json")
    if not os.path.exists(p):
        return None
    with open(p) as f:
        return json.load(f)


def sample(name):
    j = load(name)
    return j["samples"][0] if j else None


def times(name):
    p = os.path.join(root, name, "time.txt")
    if not os.path.exists(p):
        return None
    with open(p) as f:
        lines = f.read().split("\n")
    wall, user, sys_ = (float(x) for x in lines[0].split())
    np_, threads, when = lines[1].split()
    return wall, user + sys_, int(np_), int(threads), when


def pdf_peak(name, label, table="force_pdf"):
    """x of the largest density of a pdf CSV."""
    p = os.path.join(root, "analysis", name, f"{label}_{table}.csv")
    best = None
    with open(p) as f:
        for r in csv.DictReader(f):
            d = float(r["pdf"])
            if best is None or d > best[1]:
                best = (float(r["x"]), d)
    return best[0]


def fig(name, stem, new):
    """Copies ROOT/analysis/name/stem.svg to FIGS/new.svg; returns its path from REPORT."""
    src = os.path.join(root, "analysis", name, stem + ".svg")
    if not os.path.exists(src):
        return None
    os.makedirs(figs, exist_ok=True)
    shutil.copyfile(src, os.path.join(figs, new + ".svg"))
    return os.path.relpath(os.path.join(figs, new + ".svg"), os.path.dirname(report))


def fit(f):
    return "–" if f is None else f"{f['rate']:.2f} ± {f['error']:.2f}"


def mix_range(r):
    return "none" if r["to"] == 0 else f"({r['from']}, {r['to']}]"


def num3(v):
    return "–" if v is None else f"{v:.3f}"


def spans(b):
    s = [a for a, t in zip("xyz", b) if t]
    return ", ".join(s) if s else "none"


exists = {s: os.path.exists(os.path.join(inputs, s + ".in")) for s in samples}
ran = {s: os.path.exists(os.path.join(root, s, "final.h5")) for s in samples}
data = {s: sample(s) for s in samples if exists[s]}
try:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, check=True).stdout.strip()
    if dirty:
        commit += " with uncommitted changes"
except Exception:
    commit = "unknown"


def not_run_note(s):
    return "scripts/reproduce runs it"


out = []
w = out.append
w("# Reproducing the paper\n")
w(f"Written by `scripts/reproduce` on {datetime.date.today().isoformat()} (commit {commit}), "
  f"from the runs in `{root}/` and their analyses (`granmpi analyze`). Every number below "
  "is read from the analyses' `summary.json`; run times are whole-process times of "
  f"`{os.environ.get('GRANMPI_MPIRUN', 'mpirun.mpich')} -np N granmpi`, measured by the script (wall clock, and the CPU time of all "
  "ranks).\n")
w("## The samples\n")
w("| sample | method | what | particles (paper's) | status | ranks × threads | run time (wall) | CPU time | stage, converged | ν | z | p (Pa) |")
w("|---|---|---|---|---|---|---|---|---|---|---|---|")
for s in samples:
    if not exists[s]:
        w(f"| {s.upper()} | {method[s]} | {what[s]} | ({paper_n[s]}) | **missing**: `{inputs}/{s}.in` does not exist yet "
          f"({unlanded.get(s, 'its method has not landed')}) | | | | | | | |")
        continue
    d = data[s]
    t = times(s)
    if not ran[s]:
        failed = os.path.exists(os.path.join(root, s, "stdout.txt"))
        status = (f"**failed or interrupted**: no `{root}/{s}/final.h5` (see its stdout.txt)" if failed
                  else f"not run ({not_run_note(s)})")
        w(f"| {s.upper()} | {method[s]} | {what[s]} | ({paper_n[s]}) | {status} | | | | | | | |")
        continue
    if d is None:
        w(f"| {s.upper()} | {method[s]} | {what[s]} | ({paper_n[s]}) | not analysed | | | | | | | |")
        continue
    with open(os.path.join(inputs, s + ".in")) as f:
        current = f.read()
    status = ("run and analysed" if d["input"] == current else
              f"**stale**: run from an input that differs from today's `{inputs}/{s}.in`")
    tt = ("–", "–", "–") if t is None else (f"{t[2]} × {t[3]}", f"{t[0]:.0f} s", f"{t[1]:.0f} s")
    w(f"| {s.upper()} | {method[s]} | {what[s]} | {d['particles']:,} ({paper_n[s]}) | {status} | {tt[0]} | {tt[1]} | {tt[2]} | "
      f"{d['stage']}, {'yes' if d['converged'] else 'no'} | {d['solid_fraction']:.4f} | "
      f"{d['coordination']['z']:.3f} | {d['stress']['particle_sum_pressure']:.2f} |")
w("")


def missing(*names):
    """What keeps samples `names` out of a section: their input does not exist yet (with
    why), or they have not been run (or not analysed); "" when all are there."""
    parts = []
    m = [n for n in names if not exists[n]]
    if m:
        why = "; ".join(dict.fromkeys(unlanded.get(n, "its method has not landed") for n in m))
        parts.append(f"**{' and '.join(n.upper() for n in m)} missing** ({why})")
    r = [n for n in names if exists[n] and not ran[n]]
    if r:
        notes = "; ".join(dict.fromkeys(not_run_note(n) for n in r))
        parts.append(f"**{' and '.join(n.upper() for n in r)} not run** ({notes})")
    a = [n for n in names if exists[n] and ran[n] and not data.get(n)]
    if a:
        parts.append(f"**{' and '.join(n.upper() for n in a)} not analysed**")
    return ", ".join(parts) + ": " if parts else ""


# Against the paper, in one table: the paper's figure, ours, and whether ours falls within the
# stated tolerance (a tolerance is a judgement: it says how close "the same" is taken to be).
w("## Against the paper\n")
w("| figure | quantity | paper | ours | within |")
w("|---|---|---|---|---|")


def row(figure, quantity, paper, ours, ok, tol):
    w(f"| {figure} | {quantity} | {paper} | {ours} | {'yes' if ok else '**no**'} ({tol}) |")


for s in ["s1", "s4", "s5"]:
    d = data.get(s)
    if d and d["forces"]["beta"]:
        b = d["forces"]["beta"]["rate"]
        row("2", f"{s.upper()}: β", "≈ 1.4", f"{b:.2f}", abs(b - 1.4) <= 0.15, "± 0.15")
        f = d["forces"]["below_mean_fraction"]
        row("2", f"{s.upper()}: forces below the mean", "> 60%", f"{100 * f:.1f}%", f > 0.6, "> 60%")
        p0 = d["forces"]["pdf_at_zero"]
        row("2", f"{s.upper()}: pdf at zero force", "finite, > 0", f"{p0:.2f}", p0 > 0, "> 0")
# Fig. 3: what changes from S1 (isotropic) to S2 (triaxial)
if data.get("s1") and data.get("s2"):
    f1, f2 = data["s1"]["forces"], data["s2"]["forces"]
    if f1["beta"] and f2["beta"]:
        db = f2["beta"]["rate"] - f1["beta"]["rate"]
        row("3", "β nearly unchanged S1→S2", "nearly unchanged",
            f"{f1['beta']['rate']:.2f} → {f2['beta']['rate']:.2f} (Δβ = {db:+.2f})",
            abs(db) <= 0.2, "|Δβ| ≤ 0.2")
    row("3", "the peak near the mean disappears in S2", "no peak near <fn>",
        f"S2's pdf largest at {f2['peak']:.2f} <fn> (S1: {f1['peak']:.2f})",
        f2["peak"] < 0.5, "peak below 0.5 <fn>")
    a1, a2 = data["s1"]["anisotropy"], data["s2"]["anisotropy"]
    row("3", "anisotropy grows S1→S2 (a_c, a_n)", "stronger in S2",
        f"a_c {a1['a_c']:.3f} → {a2['a_c']:.3f}, a_n {a1['a_n']:.3f} → {a2['a_n']:.3f}",
        a2["a_c"] > a1["a_c"] and a2["a_n"] > a1["a_n"], "both larger in S2")
if data.get("s3") and data["s3"]["forces"]["beta"]:
    f3 = data["s3"]["forces"]
    b = f3["beta"]["rate"]
    row("4", "S3: β", "≈ 0.97", f"{b:.2f}", abs(b - 0.97) <= 0.15, "± 0.15")
    wp = f3["weak_power"]
    if wp:
        row("4", "S3: weak forces, a decreasing power law", "decreasing",
            f"a = {wp['exponent']:.3f} ± {wp['error']:.3f}", wp["decreasing"], "a > 0")
if data.get("s6"):
    c = data["s6"]["coordination"]
    row("S6", "bond coordination z", "≈ 6.1", f"{c['z']:.2f}", abs(c["z"] - 6.1) <= 0.6, "± 10%")
    row("S6", "compressive / tensile bonds", "2.97 / 3.13",
        f"{c['z_compressive']:.2f} / {c['z_tensile']:.2f}",
        abs(c["z_compressive"] - 2.97) <= 0.3 and abs(c["z_tensile"] - 3.13) <= 0.31, "± 10% each")
    wf = data["s6"]["wet_forces"]
    for side in ["compressive", "tensile"]:
        a = wf[f"alpha_{side}"]
        if a:
            row("6", f"S6: αw, {side}", "≈ 4", f"{a['rate']:.2f}", abs(a["rate"] - 4) <= 1, "± 1")
    if wf["max"] is not None:
        row("6", "S6: largest compressive fn/f0", "≈ 2", f"{wf['max']:.2f}", abs(wf["max"] - 2) <= 1, "± 1")
        row("6", "S6: smallest fn/f0 (the cut)", "−1", f"{wf['min']:.3f}", wf["min"] >= -1.0, "≥ −1")
    pc = data["s6"]["percolation"]
    for name in ["positive", "negative"]:
        sp = pc[name]["spans"]
        row("9", f"S6: largest {name} cluster spans x, y, z", "yes", spans(sp), all(sp), "all three")
if data.get("s7") and data["s7"]["wet_forces"]:
    s7 = data["s7"]
    r = s7["stress"]["particle_sum_pressure"] / s7["wet_forces"]["p0"]
    row("7", "S7: pm/p0", "≈ 0.5", f"{r:.2f}", abs(r - 0.5) <= 0.1, "± 0.1")
w("")

# Fig. 2: S1 vs S4
w("## Fig. 2: S1 (CD) vs S4 (MD), pdf of fn/<fn>\n")
w("Paper: exponential fall-off of the strong forces with β ≈ 1.4 for both; a small peak just "
  "below the mean; a finite value at zero force; more than 60% of the forces below the mean.\n")
rows = []
for s in ["s1", "s4", "s5"]:
    if s in data and data[s]:
        f = data[s]["forces"]
        chi = (f["beta"] or {}).get("chi2_dof")
        chi = "–" if chi is None else f"{chi:.2f}"
        rows.append(f"| {s.upper()} | {fit(f['beta'])} (fn ≥ <fn>, χ²/dof {chi}) | "
                    f"{100 * f['below_mean_fraction']:.1f}% | {f['pdf_at_zero']:.3f} ± {f['pdf_at_zero_error']:.3f} | "
                    f"{num3(f['peak'])} | {num3(f['max'])} |")
if rows:
    have1, have4 = bool(data.get("s1")), bool(data.get("s4"))
    if have1 and have4:
        w("S1 (contact dynamics, rigid spheres) against S4 (molecular dynamics, soft spheres):")
    elif have4:
        w(missing("s1") + "S4 alone for now.")
    elif have1:
        w(missing("s4") + "S1 alone for now.")
    else:
        w(missing("s1", "s4") + "neither S1 nor S4; S5 alone.")
    w("\n| sample | β | below the mean | P(0) | pdf largest at | largest fn/<fn> |\n|---|---|---|---|---|---|")
    out.extend(rows)
    if data.get("s5"):
        w("\n(S5, the same protocol as S4 at 100 Pa, is shown for comparison.)\n")
    else:
        w("")
    for s in ["s1-s4", "s4", "s1"]:
        p = fig(s, "force_pdf", "fig2_force_pdf") if load(s) else None
        q = fig(s, "force_pdf_log", "fig2_force_pdf_log") if load(s) else None
        if p:
            w(f"![pdf of fn/<fn>]({p}) ![log-linear]({q})\n")
            break
else:
    w(missing("s1", "s4", "s5") + "nothing to show yet.\n")
w("## Fig. 3: S1 vs S2 (anisotropy)\n")
w("Paper: anisotropy strengthens strong and weak forces; β nearly unchanged; the peak near the "
  "mean disappears and weak forces become nearly uniform.\n")


def triaxial_last(s):
    """The last row of the run's triaxial table (the first triaxial-<k>.csv found), or None."""
    d = os.path.join(root, s)
    tables = sorted(n for n in os.listdir(d) if n.startswith("triaxial-") and n.endswith(".csv")) \
        if os.path.isdir(d) else []
    for n in tables:
        with open(os.path.join(d, n)) as f:
            rs = list(csv.DictReader(f))
        if rs:
            return n, {k: float(v) for k, v in rs[-1].items()}
    return None


if data.get("s1") and data.get("s2"):
    d1, d2 = data["s1"], data["s2"]

    def cmp(quantity, fmt):
        w(f"| {quantity} | {fmt(d1)} | {fmt(d2)} |")

    def weak(d):
        p = d["forces"]["weak_power"]
        return "–" if not p else (f"{p['exponent']:.3f} ± {p['error']:.3f} "
                                  f"({'decreasing' if p['decreasing'] else 'not decreasing'})")

    w("| quantity | S1 (isotropic) | S2 (triaxial) |\n|---|---|---|")
    cmp("stage, converged", lambda d: f"{d['stage']}, {'yes' if d['converged'] else 'no'}")
    cmp("β (fn ≥ <fn>)", lambda d: fit(d["forces"]["beta"]))
    cmp("forces below the mean", lambda d: f"{100 * d['forces']['below_mean_fraction']:.1f}%")
    cmp("P(0)", lambda d: f"{d['forces']['pdf_at_zero']:.3f} ± {d['forces']['pdf_at_zero_error']:.3f}")
    cmp("pdf largest at (fn/<fn>)", lambda d: num3(d["forces"]["peak"]))
    cmp("largest fn/<fn>", lambda d: num3(d["forces"]["max"]))
    cmp("weak forces P ∝ (fn/<fn>)^(−a) on [0.01, 1]: a", weak)
    cmp("fabric anisotropy a_c", lambda d: num3(d["anisotropy"]["a_c"]))
    cmp("normal-force anisotropy a_n", lambda d: num3(d["anisotropy"]["a_n"]))
    cmp("tangential-force anisotropy a_t", lambda d: num3(d["anisotropy"]["a_t"]))
    cmp("q/p estimated, (6/5)(a_c + a_n + a_t)", lambda d: num3(d["anisotropy"]["q_over_p_estimate"]))
    cmp("q/p measured, Σ V_i σ_i / V", lambda d: num3(d["stress"]["q_over_p"]))
    cmp("coordination z", lambda d: f"{d['coordination']['z']:.3f}")
    cmp("solid fraction ν", lambda d: f"{d['solid_fraction']:.4f}")
    cmp("p (Pa)", lambda d: f"{d['stress']['particle_sum_pressure']:.2f}")
    w("\n(q = σ₁ − σ₃ and p = tr σ / 3 of the particle stresses summed over the box; the "
      "estimate is the stress–force–fabric relation of the analysis, `granmpi analyze`.)\n")
    tx = triaxial_last("s2")
    if tx:
        name, r = tx
        w(f"S2's triaxial stage at its end (`{root}/s2/{name}`, last row): axial strain "
          f"{r['axial_strain']:.4f}, volumetric strain {r['volumetric_strain']:.4f} "
          f"((V0 − V)/V0, contraction positive), q/p = {r['q_over_p']:.3f} from the walls "
          f"(axial {r['axial_stress']:.2f} Pa, lateral {r['lateral_stress']:.2f} Pa).\n")
    else:
        w(f"(No triaxial table in `{root}/s2/`.)\n")
    p = fig("s1-s2", "force_pdf", "fig3_force_pdf") if load("s1-s2") else None
    q = fig("s1-s2", "force_pdf_log", "fig3_force_pdf_log") if load("s1-s2") else None
    if p:
        w(f"![S1 vs S2, pdf of fn/<fn>]({p}) ![log-linear]({q})\n")
    w(f"The mean force by direction is in each sample's analysis "
      f"(`{root}/analysis/s1/report.md`, `s2/report.md`).\n")
else:
    w(missing("s1", "s2") + "nothing to compare yet. The analysis computes the fabric and force "
      "anisotropies (a_c, a_n, a_t) and the mean force by direction for any file.\n")
w("## Fig. 4: S3 (polyhedra), log-linear and log-log\n")
w("Paper: exponential tail with β ≈ 0.97; a decreasing power law for weak forces.\n")
w(missing("s3") + "The weak-force power-law fit is reported for every file (S3's forces are "
  "those of its pairs, the sums over each pair's contact points):\n")
w("| sample | β (fn ≥ <fn>) | weak forces P ∝ (fn/<fn>)^(−a) on [0.01, 1] | below the mean | "
  "pairs by kind: vertex, edge, face |\n|---|---|---|---|---|")
for s in ["s3", "s1", "s2", "s4", "s5", "s6", "s7"]:
    if s in data and data[s] and data[s]["forces"]["weak_power"]:
        f = data[s]["forces"]
        p = f["weak_power"]
        kinds = "–"
        if f.get("touch"):
            t = f["touch"]
            kinds = ", ".join(f"{100 * k / max(sum(t), 1):.1f}%" for k in t)
        w(f"| {s.upper()} | {fit(f['beta'])} | a = {p['exponent']:.3f} ± {p['error']:.3f} "
          f"({'decreasing' if p['decreasing'] else 'not decreasing'}) | "
          f"{100 * f['below_mean_fraction']:.1f}% | {kinds} |")
w("")
for s in ["s1-s3", "s3"]:
    p = fig(s, "force_pdf_log", "fig4_force_pdf_log") if load(s) else None
    q = fig(s, "force_pdf_loglog", "fig4_force_pdf_loglog") if load(s) else None
    if p:
        w(f"![S3, pdf of fn/<fn>, log-linear]({p}) ![log-log]({q})\n")
        break
# S6 / S7
w("## Fig. 5: S6 and S7, force networks\n")
w("Paper: maps of tensile (green) and compressive (red) forces in a slice about three "
  "diameters thick, segments between particle centres, thickness proportional to force.\n")
for s in ["s6", "s7"]:
    p = fig(s, f"{s.upper()}_force_network", f"fig5_{s}_force_network") if load(s) else None
    if p:
        w(f"{s.upper()}:\n\n![{s} force network]({p})\n")
w("## S6: bond coordination\n")
w("Paper: z ≈ 6.1, about 2.97 compressive and 3.13 tensile bonds per particle.\n")
if data.get("s6"):
    c = data["s6"]["coordination"]
    w(f"Ours: z = {c['z']:.2f}: {c['z_compressive']:.2f} compressive and {c['z_tensile']:.2f} "
      f"tensile bonds per particle; {100 * c['rattler_fraction']:.1f}% rattlers.\n")
w("## Fig. 6: S6, pdf of fn/f0\n")
w("Paper: two nearly symmetric exponentials exp(−αw |fn|/f0) with αw ≈ 4; the tensile side "
  "cut off at fn = −f0; compressive forces up to about 2 f0; a distinct peak at fn = 0.\n")
if data.get("s6"):
    wf = data["s6"]["wet_forces"]
    peak = pdf_peak("s6", "S6", "force_pdf_f0")
    w(f"Ours: αw = {fit(wf['alpha_compressive'])} (compressive side), "
      f"{fit(wf['alpha_tensile'])} (tensile side, fitted on [0, 1] with the cut); fn/f0 from "
      f"{num3(wf['min'])} to {num3(wf['max'])}; the pdf is largest at fn/f0 = {peak:.3f} "
      f"(f0 = {wf['f0']:.4e} N, p0 = {wf['p0']:.2f} Pa).\n")
    p = fig("s6", "force_pdf_f0", "fig6_s6_force_pdf_f0")
    w(f"![S6 pdf of fn/f0]({p})\n")
w("## Fig. 7: S7 vs S5, both over f0\n")
w("Paper: the symmetry is broken; the compressive exponent is close to the dry sample's; a "
  "peak at zero force. Also pm/p0 ≈ 0.5.\n")
ov = load("s7-s5")
if ov and ov.get("overlay") and data.get("s7") and data["s7"]["wet_forces"]:
    o = ov["overlay"]
    for f in o["over_f0"]:
        w(f"- {f['label']} over the f0 of {o['reference']}: compressive α = {fit(f['alpha_compressive'])}, "
          f"largest fn/f0 = {num3(f['max'])}")
    s7 = data["s7"]
    w(f"- S7 tensile side: αw = {fit(s7['wet_forces']['alpha_tensile'])}; "
      f"pm/p0 = {s7['stress']['particle_sum_pressure'] / s7['wet_forces']['p0']:.2f} "
      f"(Σ V_i σ_i / V over p0).\n")
    p = fig("s7-s5", "force_pdf_f0", "fig7_s7_s5_force_pdf_f0")
    w(f"![S7 vs S5 over f0]({p})\n")
w("## Fig. 8: S6, pdf of particle pressures over p0\n")
w("Paper: symmetric, peaked at 0, exponential sides.\n")
if data.get("s6"):
    pr = data["s6"]["pressure"]
    peak = pdf_peak("s6", "S6", "pressure_pdf")
    w(f"Ours: mean p/p0 = {pr['mean'] / pr['scale']:.3f}, standard deviation "
      f"{pr['std'] / pr['scale']:.3f} p0; {100 * pr['positive_fraction']:.1f}% positive, "
      f"{100 * pr['negative_fraction']:.1f}% negative; the pdf is largest at p/p0 = {peak:.3f}.\n")
    p = fig("s6", "pressure_pdf", "fig8_s6_pressure_pdf")
    w(f"![S6 pressure pdf]({p})\n")
w("## Fig. 9: S6, bi-percolation of positive and negative pressures\n")
w("Paper: particles of positive and of negative pressure form two separate phases, each "
  "percolating through the sample, filamentary, with weak pressures at the interface.\n")
for s in ["s6", "s7"]:
    if not data.get(s):
        continue
    pc = data[s]["percolation"]
    for name, ph in [("positive", pc["positive"]), ("negative", pc["negative"])]:
        w(f"- {s.upper()}, {name} phase: {100 * ph['fraction']:.1f}% of the particles in "
          f"{ph['clusters']} clusters; the largest holds {100 * ph['largest_fraction']:.1f}% of the phase "
          f"and spans {spans(ph['spans'])}; mean p/p0 {num3(ph['mean_pressure_interface'])} at the "
          f"interface against {num3(ph['mean_pressure_bulk'])} in the bulk.")
    w(f"- {s.upper()}: {100 * pc['interface_fraction']:.1f}% of the particles touch the other phase.")
    mix = ", ".join(f"{mix_range(r)}: {num3(r['mean_abs_pressure'])}" for r in pc["by_mixing"])
    w(f"- {s.upper()}: mean |p|/p0 by the share of a particle's contacts leading to the other "
      f"sign: {mix}.\n")
p = fig("s6", "S6_pressure_sign", "fig9_s6_pressure_sign") if load("s6") else None
if p:
    w(f"![S6 pressure signs]({p})\n")
w("## The analyses\n")
w(f"Each sample's full report (every table, every figure in SVG and PNG) is in "
  f"`{root}/analysis/<sample>/report.md` after a run of the script; the overlays in "
  f"`{root}/analysis/s1-s4`, `s1-s2`, `s7-s5`, `s6-s7` when both samples exist.\n")
with open(report, "w") as f:
    f.write("\n".join(out) + "\n")
