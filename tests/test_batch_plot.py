"""The batch summary figure on tasks whose values numpy's histogram cannot split."""

import numpy as np
from matplotlib.image import imread

from splinemotion.batch_plot import summary_figure


def row(clip, rms, clearance):
    return {"robot": "talos", "clip": clip, "status": "passed", "rms": rms,
            "worst_velocity_ratio": 1.0, "worst_torque_ratio": 0.5,
            "min_capsule_clearance": clearance}


def test_values_alike_to_rounding_still_draw(tmp_path):
    """Two clips whose least clearance differs by one ulp (the batch example's two clips
    both at the 1 cm margin): numpy's histogram refuses 5 bins there; the figure is drawn
    with one bin around the value."""
    clearance = 0.01
    rows = [row("a", 0.2, clearance), row("b", 0.3, np.nextafter(clearance, 1.0))]
    path = summary_figure(rows, tmp_path / "summary.png")
    image = imread(path)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert image.std() > 0.01  # not a blank canvas
