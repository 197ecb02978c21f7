"""Reports of a calibration or a verification: PNG plots and a short Markdown summary.

``write_calibration_report`` (``tactcal calibrate --report DIR``):

- ``normal.png``: the normal estimate over the EP1/EP2 updates (paper Fig. 6),
- ``translation.png``: the translation estimate over EP3 (paper Figs. 7, 8),
- ``contacts.png``: the contact's path on the pad, one panel per phase,
- ``residuals.png``: the batch refinement's residuals, histogram and in order,
- ``report.md``: the key numbers, the estimate after each phase, the plots, the provenance;
- ``report.html``: the same as one self-contained page, the plots inlined.

``write_verification_report`` (``tactcal verify --report DIR``):
``contacts.png``, ``pivot.png`` (drift per axis), ``tracking.png`` (each side),
``chain.png`` (the chain's contact point in the world), ``report.md`` and ``report.html``.

With ``truth`` (simulation), the plots show the error against the true tool.
Every figure is rendered in memory first, then each file is written
atomically; a report never goes into a non-empty directory without ``force``.
Matplotlib's object API with the Agg canvas: no display, no global state.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.ndimage import median_filter

from tactcal.atomic import OutputExists, atomic_write
from tactcal.errors import InputError
from tactcal.frames import rotation_angle, rpy

PHASE_COLOURS = {"teach_in": "tab:gray", "settle": "tab:olive", "ep1": "tab:blue",
                 "goto": "tab:cyan", "ep3": "tab:orange", "ep2": "tab:green",
                 "pivot": "tab:purple", "track": "tab:green", "retreat": "tab:brown"}


def check_report_dir(out_dir: Path, force: bool) -> None:
    """Fail before any work if the report would go into a non-empty directory without leave."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--report: {out_dir} is a file, not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise OutputExists(f"--report: {out_dir} is not empty; pass --force to write into it")


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _write_all(out_dir: Path, files: dict[str, bytes | str], force: bool) -> list[Path]:
    check_report_dir(out_dir, force)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in files.items():
        path = out_dir / name
        atomic_write(path, data, force=True)  # the directory was checked as a whole
        paths.append(path)
    return paths


def _pad(ax, sensor_size_mm: tuple[float, float]) -> None:
    hx, hy = sensor_size_mm[0] / 2, sensor_size_mm[1] / 2
    ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], color="black", lw=1)
    ax.set_xlim(-hx - 2, hx + 2)
    ax.set_ylim(-hy - 2, hy + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(True, alpha=0.3)


def _segments(phase: np.ndarray) -> list[tuple[str, int, int]]:
    """Runs of equal phase: (name, start, stop)."""
    out = []
    start = 0
    for i in range(1, len(phase) + 1):
        if i == len(phase) or phase[i] != phase[start]:
            out.append((str(phase[start]), start, i))
            start = i
    return out


def _contacts_figure(arr: dict, phases: list[str], title: str, pad_m: tuple[float, float],
                     extra=None) -> Figure:
    runs = [r for r in _segments(arr["phase"]) if r[0] in phases]
    n = max(1, len(runs))
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.6 * cols, 3.6 * rows + 0.4), layout="constrained")
    fig.suptitle(title)
    size = (pad_m[0] * 1000, pad_m[1] * 1000)
    for k, (name, a, b) in enumerate(runs):
        ax = fig.add_subplot(rows, cols, k + 1)
        _pad(ax, size)
        ok = arr["ok"][a:b]
        c = arr["c"][a:b][ok] * 1000
        if len(c):
            ax.plot(c[:, 0], c[:, 1], color=PHASE_COLOURS.get(name, "tab:blue"), lw=0.8)
            ax.plot(c[0, 0], c[0, 1], "o", color="black", ms=3)
        ax.set_title(f"{name} ({b - a} ticks)", fontsize=9)
        if extra is not None:
            extra(ax, name)
    return fig


# --------------------------------------------------------------------------- calibration


def _trace_figure(trace, truth_vec: np.ndarray | None, ylabel: str, title: str,
                  scale: float = 1.0) -> Figure:
    fig = Figure(figsize=(8, 6), layout="constrained")
    fig.suptitle(title)
    t = np.asarray(trace.t, float)
    v = np.asarray(trace.value, float).reshape(-1, 3) * scale
    ph = np.asarray(trace.phase, dtype=object)
    for i, axis in enumerate("xyz"):
        ax = fig.add_subplot(3, 1, i + 1)
        if len(t):
            for name, a, b in _segments(ph):
                y = v[a:b, i] - (truth_vec[i] * scale if truth_vec is not None else 0.0)
                ax.plot(t[a:b], y, ".-", ms=2, lw=0.8, color=PHASE_COLOURS.get(name, "tab:blue"),
                        label=name)
        if truth_vec is not None:
            ax.axhline(0.0, color="black", lw=0.8, ls="--")
        ax.set_ylabel(f"{axis}: {ylabel}")
        ax.grid(True, alpha=0.3)
        if i == 0 and len(t):
            handles, labels = ax.get_legend_handles_labels()
            uniq = dict(zip(labels, handles, strict=False))
            ax.legend(uniq.values(), uniq.keys(), fontsize=8, loc="upper right")
    ax.set_xlabel("time (s)")
    if not len(t):
        fig.text(0.5, 0.5, "no online updates in this run", ha="center")
    return fig


def _residuals_figure(res_m: np.ndarray, rms_m: float) -> Figure:
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    fig.suptitle(f"batch refinement residuals ({len(res_m)} samples, rms {rms_m * 1000:.3f} mm)")
    r = np.asarray(res_m) * 1000
    ax = fig.add_subplot(1, 2, 1)
    ax.hist(r, bins=60, color="tab:blue")
    ax.set_xlabel("|residual| (mm)")
    ax.set_ylabel("samples")
    ax = fig.add_subplot(1, 2, 2)
    ax.plot(r, lw=0.5, color="tab:blue")
    ax.set_xlabel("sample (in time order)")
    ax.set_ylabel("|residual| (mm)")
    ax.grid(True, alpha=0.3)
    return fig


def _fmt_pose(R: np.ndarray, r: np.ndarray) -> str:
    return (f"{' '.join(f'{v * 1000:8.3f}' for v in r)} | "
            f"{' '.join(f'{v:8.3f}' for v in np.degrees(rpy(R)))}")


def write_calibration_report(result, out_dir: Path, truth: np.ndarray | None = None,
                             force: bool = False) -> list[Path]:
    """Plots and report.md for a :class:`tactcal.run.procedure.CalibrationResult`."""
    out_dir = Path(out_dir)
    check_report_dir(out_dir, force)
    est = result.estimator
    if est is None:
        raise InputError("report: the calibration result carries no estimator data")
    n_true = truth[:3, 2] if truth is not None else None
    files: dict[str, bytes | str] = {}
    # normal in the flange frame: e_R_s z axis
    files["normal.png"] = _png(_trace_figure(
        est.normal_trace, n_true, "error" if truth is not None else "n",
        "normal estimate over the EP1/EP2 updates (flange frame)"
        + (", minus the truth" if truth is not None else "")))
    files["translation.png"] = _png(_trace_figure(
        est.translation_trace, truth[:3, 3] if truth is not None else None,
        "error (mm)" if truth is not None else "r_es (mm)",
        "translation estimate over EP3 (online, Eq. 12-14)"
        + (", minus the truth" if truth is not None else ""), scale=1000.0))
    arr = est.capture.arrays()
    files["contacts.png"] = _png(_contacts_figure(
        arr, ["settle", "ep1", "goto", "ep3", "ep2"], "contact on the pad, per phase (sensor frame)",
        est.sensor.size_m))
    files["residuals.png"] = _png(_residuals_figure(result.batch.residuals_m, result.batch.rms_m))
    files["report.md"] = _calibration_md(result, truth)
    files["report.html"] = _page(files, "tactcal calibration report")
    return _write_all(out_dir, files, force)


def _page(files: dict[str, bytes | str], title: str) -> str:
    """report.html: report.md with its plots inlined (one file to pass on)."""
    from tactcal.result.report_html import to_html

    images = {k: v for k, v in files.items() if isinstance(v, bytes)}
    return to_html(str(files["report.md"]), images, title)


def _provenance_md(provenance: dict) -> list[str]:
    """Where the result comes from: the frame's provenance, one row per key."""
    if not provenance:
        return []
    rows = ["## Provenance", "", "| | |", "|---|---|"]
    for key, value in provenance.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        rows.append(f"| {key} | {str(value).replace('|', '/')} |")
    return rows + [""]


def _calibration_md(result, truth: np.ndarray | None) -> str:
    frame, est, batch = result.frame, result.estimator, result.batch
    T = frame.T
    lines = ["# tactcal calibration report", "",
             f"Frame `{frame.parent_frame}` -> `{frame.child_frame}`.", "",
             "| | x | y | z |", "|---|---:|---:|---:|",
             "| translation (mm) | " + " | ".join(f"{v * 1000:.3f}" for v in T[:3, 3]) + " |",
             "| 1-sigma (mm) | " + " | ".join(
                 f"{v * 1000:.4f}" for v in frame.quality.get("std_translation_m", [np.nan] * 3)) + " |",
             "| rotation rpy (deg) | " + " | ".join(f"{v:.3f}" for v in np.degrees(frame.rpy)) + " |",
             "| online (paper) translation (mm) | "
             + " | ".join(f"{v * 1000:.3f}" for v in result.online_r_es) + " |"]
    if truth is not None:
        lines.append("| truth translation (mm) | "
                     + " | ".join(f"{v * 1000:.3f}" for v in truth[:3, 3]) + " |")
        et = np.linalg.norm(T[:3, 3] - truth[:3, 3]) * 1000
        er = np.degrees(rotation_angle(T[:3, :3], truth[:3, :3]))
        lines += ["", f"Error against the true tool: **{et:.3f} mm, {er:.4f} deg**."]
    lines += ["", f"Batch refinement: {batch.n_samples} samples, residual rms "
              f"{batch.rms_m * 1000:.3f} mm. Robot moved {result.robot_time_s:.1f} s "
              f"in {result.ticks} ticks.", ""]
    if result.warnings:
        lines += ["Warnings:", ""] + [f"- {w}" for w in result.warnings] + [""]
    lines += ["## The estimate after each phase", "",
              "| phase | t (s) | r_es x y z (mm) | rpy (deg) |"
              + (" error (mm, deg) |" if truth is not None else ""),
              "|---|---:|---|---|" + ("---:|" if truth is not None else "")]
    for s in est.snapshots:
        row = f"| {s.phase} | {s.t:.2f} | " + _fmt_pose(s.e_R_s, s.r_es) + " |"
        if truth is not None:
            row += (f" {np.linalg.norm(s.r_es - truth[:3, 3]) * 1000:.2f}, "
                    f"{np.degrees(rotation_angle(s.e_R_s, truth[:3, :3])):.3f} |")
        lines.append(row)
    row = f"| **refined (batch)** | | {_fmt_pose(T[:3, :3], T[:3, 3])} |"
    if truth is not None:
        row += (f" {np.linalg.norm(T[:3, 3] - truth[:3, 3]) * 1000:.3f}, "
                f"{np.degrees(rotation_angle(T[:3, :3], truth[:3, :3])):.4f} |")
    lines.append(row)
    lines += ["", "The translation before EP3 is the starting guess (zero), not an estimate.", "",
              "## Plots", "",
              "- [normal estimate (EST2), paper Fig. 6](normal.png)", "", "![normal](normal.png)", "",
              "- [translation estimate (EST3), paper Figs. 7-8](translation.png)", "",
              "![translation](translation.png)", "",
              "- [contact on the pad per phase](contacts.png)", "", "![contacts](contacts.png)", "",
              "- [batch residuals](residuals.png)", "", "![residuals](residuals.png)", ""]
    lines += _provenance_md(frame.provenance)
    return "\n".join(lines)


# --------------------------------------------------------------------------- verification


def _pivot_figure(result, filt: int) -> Figure:
    arr, p = result.samples, result.pivot
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    fig.suptitle(f"pivot test: contact drift (max {p.get('max_drift_mm', np.nan):.3f} mm)")
    ax = fig.add_subplot(1, 1, 1)
    use = (arr["phase"] == "pivot") & arr["ok"]
    ref = p.get("start_contact_m")
    if use.any() and ref is not None:
        t = arr["t"][use] - arr["t"][use][0]
        c = median_filter(arr["c"][use, :2], size=(max(filt, 1), 1), mode="nearest")
        d = np.linalg.norm(c - np.asarray(ref), axis=1) * 1000
        after = t >= result.params.hold_s  # c0 is taken at the end of the first hold
        ax.plot(t[after], d[after], lw=0.8, color="tab:purple", label="|c - c0| (filtered)")
        per = float(p.get("per_axis_s", 0.0))
        for i, name in enumerate(p.get("drift_mm", {})):
            if per > 0:
                ax.axvspan(i * per, (i + 1) * per, alpha=0.05 + 0.05 * (i % 2), color="tab:purple")
                ax.text((i + 0.5) * per, 0, f"about {name}", ha="center", va="bottom", fontsize=8)
    _draw_limit(ax, result, "pivot drift")
    ax.set_xlabel("time in the test (s)")
    ax.set_ylabel("drift (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _draw_limit(ax, result, name: str) -> bool:
    """The limit of the result's check ``name`` as a dashed red line; False if it has none."""
    limit = next((c.limit for c in result.checks if c.name == name), None)
    if limit is not None:
        ax.axhline(limit, color="tab:red", ls="--", lw=1, label="limit")
    return limit is not None


def _tracking_figure(result) -> Figure:
    sides = result.tracking.get("sides", [])
    fig = Figure(figsize=(8, 3.6), layout="constrained")
    fig.suptitle(f"tracking test: distance from the goal after each side "
                 f"(max {result.tracking_error_mm:.3f} mm)")
    ax = fig.add_subplot(1, 1, 1)
    if sides:
        e = [s["error_mm"] for s in sides]
        labels = [f"{i + 1}\n{s['length_mm']:.0f} mm" for i, s in enumerate(sides)]
        ax.bar(range(len(e)), e, color="tab:green")
        ax.set_xticks(range(len(e)), labels, fontsize=8)
    if _draw_limit(ax, result, "tracking error"):
        ax.legend(fontsize=8)
    ax.set_xlabel("side (and its length)")
    ax.set_ylabel("error (mm)")
    ax.grid(True, alpha=0.3, axis="y")
    return fig


def _chain_figure(result, filt: int) -> Figure:
    arr, ch = result.samples, result.chain
    fig = Figure(figsize=(8, 4), layout="constrained")
    fig.suptitle(f"the chain's contact point in the world, minus its median "
                 f"(max {ch.get('max_mm', np.nan):.3f} mm)")
    ax = fig.add_subplot(1, 1, 1)
    use = arr["ok"] & np.isin(arr["phase"], ("pivot", "track"))
    tip = ch.get("tip_world_m")
    if use.any() and tip is not None:
        R, r = result.frame.rotation, result.frame.translation
        x = arr["p_e"][use] + np.einsum("nij,nj->ni", arr["R_e"][use], r + arr["c"][use] @ R.T)
        x = median_filter(x, size=(max(filt, 1), 1), mode="nearest")
        d = (x - np.asarray(tip)) * 1000
        t = arr["t"][use]
        for i, axis in enumerate("xyz"):
            ax.plot(t, d[:, i], lw=0.7, label=f"world {axis}")
        ax.plot(t, np.linalg.norm(d, axis=1), lw=1, color="black", label="distance")
        ph = arr["phase"][use]
        cut = np.flatnonzero(ph[1:] != ph[:-1])
        for i in cut:
            ax.axvline(t[i + 1], color="gray", lw=0.8, ls=":")
    _draw_limit(ax, result, "chain error")
    ax.set_xlabel("time (s): pivot test, then tracking test")
    ax.set_ylabel("mm")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=5)
    return fig


def write_verification_report(result, out_dir: Path, truth: np.ndarray | None = None,
                              force: bool = False) -> list[Path]:
    """Plots and report.md for a :class:`tactcal.run.verification.VerificationResult`."""
    out_dir = Path(out_dir)
    check_report_dir(out_dir, force)
    sides = result.tracking.get("sides", [])

    def goals(ax, name: str) -> None:
        if name == "track" and sides:
            g = np.array([s["goal_m"] for s in sides]) * 1000
            st = np.array(sides[0]["start_m"]) * 1000
            path = np.vstack([st, g])
            ax.plot(path[:, 0], path[:, 1], "--", color="black", lw=0.7)
            ax.plot(g[:, 0], g[:, 1], "x", color="tab:red", ms=6)

    files: dict[str, bytes | str] = {}
    files["contacts.png"] = _png(_contacts_figure(
        result.samples, ["pivot", "track"], "contact on the pad (sensor frame): pivot test, "
        "tracking test (goals x)", result.pad_m, extra=goals))
    filter_samples = result.params.filter_samples
    files["pivot.png"] = _png(_pivot_figure(result, filter_samples))
    files["tracking.png"] = _png(_tracking_figure(result))
    files["chain.png"] = _png(_chain_figure(result, filter_samples))
    files["report.md"] = _verification_md(result, truth)
    files["report.html"] = _page(files, "tactcal verification report")
    return _write_all(out_dir, files, force)


def _verification_md(result, truth: np.ndarray | None) -> str:
    T = result.frame.T
    lines = ["# tactcal verification report", "",
             f"Verdict: **{'PASS' if result.passed else 'FAIL'}**", "",
             f"Frame under test: `{result.frame.parent_frame}` -> `{result.frame.child_frame}`, "
             f"translation (mm) {', '.join(f'{v * 1000:.3f}' for v in T[:3, 3])}, "
             f"rpy (deg) {', '.join(f'{v:.3f}' for v in np.degrees(result.frame.rpy))}.", "",
             "| check | value | limit | verdict | what it measures |", "|---|---:|---:|---|---|"]
    for c in result.checks:
        lines.append(f"| {c.name} | {c.value:.3f} {c.unit} | {c.limit:.3f} {c.unit} | "
                     f"{'pass' if c.passed else '**FAIL**'} | {c.text} |")
    drift = result.pivot.get("drift_mm", {})
    lines += ["", "Pivot drift per axis (mm): "
              + ", ".join(f"{k} {v:.3f}" for k, v in drift.items()) + ".",
              "", "Tracking error per side (mm): "
              + ", ".join(f"{s['error_mm']:.3f}" for s in result.tracking.get("sides", []))
              + f"; RMS distance from the straight sides "
              f"{result.tracking.get('rms_cross_track_mm', np.nan):.3f} mm.", "",
              f"Chain error: max {result.chain.get('max_mm', np.nan):.3f} mm, rms "
              f"{result.chain.get('rms_mm', np.nan):.3f} mm over {result.chain.get('samples', 0)} "
              "samples.", ""]
    if truth is not None and result.truth:
        lines += [f"Simulation, against the true tool: {result.truth['translation_mm']:.3f} mm, "
                  f"{result.truth['rotation_deg']:.4f} deg.", ""]
    if result.warnings:
        lines += ["Warnings:", ""] + [f"- {w}" for w in result.warnings] + [""]
    lines += [f"Robot moved {result.robot_time_s:.1f} s in {result.ticks} ticks.", "",
              "## Plots", "",
              "- [contact on the pad](contacts.png)", "", "![contacts](contacts.png)", "",
              "- [pivot drift](pivot.png)", "", "![pivot](pivot.png)", "",
              "- [tracking error per side](tracking.png)", "", "![tracking](tracking.png)", "",
              "- [chain error](chain.png)", "", "![chain](chain.png)", ""]
    lines += _provenance_md(result.frame.provenance)
    return "\n".join(lines)
