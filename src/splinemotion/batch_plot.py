"""The batch's summary page: how a library's clips track and how near each limit they come."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from splinemotion.output import atomic_file  # noqa: E402

PANELS = (("rms", "RMS angle error to the reference [rad]"),
          ("worst_velocity_ratio", "worst |velocity| / limit"),
          ("worst_torque_ratio", "worst |torque| / limit"),
          ("min_capsule_clearance", "least capsule clearance [m]"))


def summary_figure(rows: list[dict], path: Path) -> Path:
    """Histograms over the tasks of the tracking error and each limit's worst ratio, and the
    10 tasks with the largest error named, to ``path`` (PNG)."""
    figure, axes = plt.subplots(1, len(PANELS) + 1, figsize=(18, 4))
    for axis, (key, label) in zip(axes, PANELS):
        values = np.array([r[key] for r in rows if isinstance(r.get(key), (int, float))])
        if len(values):
            low, high = float(values.min()), float(values.max())
            pad = 1e-6 * max(abs(high), abs(low), 1.0)
            if high - low < pad:  # tasks alike to rounding: numpy cannot split the range
                axis.hist(values, bins=1, range=(low - pad, high + pad), color="tab:blue")
            else:
                axis.hist(values, bins=min(30, max(5, len(values))), color="tab:blue")
        axis.set_xlabel(label)
        axis.set_ylabel("tasks")
    worst = sorted((r for r in rows if isinstance(r.get("rms"), (int, float))),
                   key=lambda r: -r["rms"])[:10]
    axes[-1].axis("off")
    axes[-1].set_title("largest tracking error")
    lines = [f"{r['robot']}/{r['clip']}: {r['rms']:.3f} rad ({r['status']})" for r in worst]
    failed = [r for r in rows if r["status"] != "passed"]
    lines += ["", f"{len(rows) - len(failed)} of {len(rows)} tasks passed"]
    axes[-1].text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=8,
                  transform=axes[-1].transAxes)
    figure.tight_layout()
    with atomic_file(path) as tmp:
        figure.savefig(tmp, dpi=90, format="png")
    plt.close(figure)
    return path
