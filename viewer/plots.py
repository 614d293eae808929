"""Figures people would rather look at than tables: gain curves with the switching points."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display needed, none is there in CI
import matplotlib.pyplot as plt  # noqa: E402

PANEL_TITLES = {
    "defl_tyre": ("tyre deflection / input", "gain (m/m)"),
    "a_body": ("body acceleration / input", "gain (m/s² per m)"),
    "defl_susp": ("suspension deflection / input", "gain (m/m)"),
}
STYLES = {
    "min": {"color": "tab:blue", "linestyle": "--", "marker": "."},
    "max": {"color": "tab:orange", "linestyle": "--", "marker": "."},
    "adaptive": {"color": "tab:red", "linestyle": "-", "marker": "o", "markersize": 3, "linewidth": 2},
}


def plot_gain_curves(path: str | Path, frequencies_hz, curves: dict[str, dict[str, list[float]]],
                     points_hz: list[float], title: str) -> None:
    """One panel per output (tyre deflection, body acceleration, suspension deflection), each with
    the strategies' first-harmonic gains over frequency and the switching points as vertical lines."""
    fig, axes = plt.subplots(1, len(PANEL_TITLES), figsize=(15, 4.6), constrained_layout=True)
    for ax, (output, (panel, ylabel)) in zip(axes, PANEL_TITLES.items(), strict=True):
        for label, gains in curves.items():
            ax.plot(frequencies_hz, gains[output], label=label, **STYLES.get(label, {}))
        for i, f in enumerate(points_hz):
            ax.axvline(f, color="0.5", linewidth=0.8, linestyle=":",
                       label="switching point" if i == 0 else None)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(panel)
        ax.set_xlabel("input frequency (Hz)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
