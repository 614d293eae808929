"""`rig report`: figures (PNG) and a report.md for a session file or a study directory."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from daq.session import open_session, read_group  # noqa: E402

from .metrics import session_metrics  # noqa: E402
from .plots import PANEL_TITLES  # noqa: E402


def _figure(path: Path, panels: list[tuple[str, list[tuple[np.ndarray, np.ndarray, str]], str]], title: str) -> None:
    fig, axes = plt.subplots(len(panels), 1, figsize=(12, 2.2 * len(panels)), sharex=True, constrained_layout=True)
    axes = np.atleast_1d(axes)
    for ax, (name, lines, unit) in zip(axes, panels, strict=True):
        for t, y, label in lines:
            ax.plot(t, y, linewidth=0.8, label=label)
        ax.set_ylabel(f"{name}\n({unit})")
        ax.grid(True, alpha=0.3)
        if len(lines) > 1:
            ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def report_session(session: Path, out: Path) -> dict:
    import tomllib

    out.mkdir(parents=True, exist_ok=True)
    with open_session(session) as f:
        fs = float(f.attrs["sample_rate_hz"])
        mode = str(f.attrs.get("mode", ""))
        config = tomllib.loads(f.attrs.get("config_toml", "") or "")
        sig = read_group(f, "signals")
        est = read_group(f, "estimates") if "estimates" in f else None
        control = read_group(f, "control") if "control" in f else None
        timing = read_group(f, "timing") if "timing" in f else None
        truth = read_group(f, "truth") if "truth" in f else None
        events = [(float(e["time"]), e["level"].decode(), e["message"].decode()) for e in f["events"][()]]
    k_m = float(config.get("plant", {}).get("tyre", {}).get("stiffness_n_m", 290000.0))
    t = sig["time"]
    _figure(out / "time_histories.png", [
        ("a_body", [(t, sig["a_body"], "a_body")], "m/s²"),
        ("a_wheel", [(t, sig["a_wheel"], "a_wheel")], "m/s²"),
        ("defl_susp", [(t, 1000 * sig["defl_susp"], "defl_susp")], "mm"),
        ("defl_tyre", [(t, 1000 * sig["defl_tyre"], "defl_tyre")], "mm"),
        ("x_input", [(t, 1000 * sig["x_input"], "x_input")], "mm"),
    ], f"time histories: {session.name}")
    figures = ["time_histories.png"]
    if est is not None and len(est["time"]):
        freq = [(est["time"], np.where(est["valid"], est["frequency_hz"], np.nan), "estimate")]
        if truth is not None and len(truth["frequency_hz"]):
            n = min(len(t), len(truth["frequency_hz"]))
            freq.append((t[:n], truth["frequency_hz"][:n], "truth"))
        panels = [("frequency", freq, "Hz"), ("amplitude", [(est["time"], est["amplitude"], "a_wheel amplitude")],
                                                 "m/s²")]
        if control is not None and len(control["time"]):
            panels.append(("damping", [(control["time"], control["damping"], "u")], "0 min .. 1 max"))
        _figure(out / "estimates_and_damping.png", panels, f"identifier and damping: {session.name}")
        figures.append("estimates_and_damping.png")
    metrics = session_metrics(sig, truth, control, timing, fs, k_m)
    status_file = session.parent / "status.json"
    if status_file.exists():
        counters = json.loads(status_file.read_text()).get("counters", {})
        metrics.update({k: counters[k] for k in ("bad_frames", "frames_missed", "lost_ring_blocks") if k in counters})
    lines = [f"# Session report: {session}", "", f"Mode {mode}, {metrics['duration_s']:.1f} s at {fs:g} Hz.", "",
             "| metric | value |", "|---|---|"]
    for key, value in metrics.items():
        lines.append(f"| {key} | {value:.6g} |" if isinstance(value, float) else f"| {key} | {value} |")
    lines += ["", *(f"![{f}]({f})" for f in figures), "", "## Events", ""]
    lines += [f"- {tt:.3f} s {lvl}: {msg}" for tt, lvl, msg in events[:200]]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    return {"figures": figures, "metrics": metrics}


def report_study(study: Path, out: Path, invariant_points_hz: dict[str, list[float]]) -> dict:
    """Gain curves of every strategy in gains.csv with the plant's invariant points per criterion."""
    out.mkdir(parents=True, exist_ok=True)
    rows = list(csv.DictReader((study / "gains.csv").open()))
    if not rows:
        raise ValueError(f"{study}/gains.csv has no rows")
    freqs = np.array([float(r["frequency_hz"]) for r in rows])
    strategies = [s for s in ("min", "max", "adaptive", "adaptive-computed", "smooth", "skyhook")
                  if f"{s}_defl_tyre" in rows[0]]
    criterion_of = {"defl_tyre": "safety", "a_body": "comfort", "defl_susp": "travel"}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    worst = {}
    for ax, (output, (title, ylabel)) in zip(axes, PANEL_TITLES.items(), strict=True):
        gains = {s: np.array([float(r[f"{s}_{output}"]) for r in rows]) for s in strategies}
        for s, g in gains.items():
            ax.plot(freqs, g, marker=".", label=s, linewidth=2 if s == "adaptive" else 1)
        pts = invariant_points_hz[criterion_of[output]]
        for i, pt in enumerate(pts):
            ax.axvline(pt, color="0.4", linestyle=":", label="invariant point" if i == 0 else None)
        lower = np.minimum(gains["min"], gains["max"])
        with np.errstate(divide="ignore", invalid="ignore"):
            worst[output] = {s: float(np.nanmax(np.where(lower > 0, g / lower, 1.0))) for s, g in gains.items()}
        ax.set(xscale="log", yscale="log", title=title, xlabel="input frequency (Hz)", ylabel=ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.savefig(out / "gain_curves.png", dpi=100)
    plt.close(fig)
    lines = [f"# Study report: {study}", "", f"{len(freqs)} steps, {freqs[0]:g}-{freqs[-1]:g} Hz. Invariant points "
             f"of the linearised plant: " + "; ".join(
                 f"{c} " + ", ".join(f"{x:.3f}" for x in pts) for c, pts in invariant_points_hz.items()) + " Hz.",
             "", "## Worst gain ratio to min(min, max)", "", "| strategy | " + " | ".join(worst) + " |",
             "|---|" + "---|" * len(worst)]
    for s in strategies:
        lines.append(f"| {s} | " + " | ".join(f"{worst[o][s]:.3f}" for o in worst) + " |")
    lines += ["", "![gain curves](gain_curves.png)"]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return {"figures": ["gain_curves.png"], "worst_ratio": worst}


