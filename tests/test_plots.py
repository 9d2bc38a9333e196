"""Learning-curve figures: every curve tellable apart, seeds still running shown where they are."""

import matplotlib.colors as mcolors
import numpy as np

from sb3_robokoop.plots import curves_figure


def _mean_lines(fig):
    return [line for line in fig.axes[0].get_lines() if line.get_label() and not line.get_label().startswith("_")]


def test_every_curve_gets_its_own_colour_and_style():
    x = np.arange(5.0)
    curves = {f"variant {k}": (x, np.full((2, 5), float(k))) for k in range(14)}
    lines = _mean_lines(curves_figure(curves, "x", "y", "t"))
    assert len(lines) == 14
    assert len({(mcolors.to_hex(line.get_color()), line.get_linestyle()) for line in lines}) == 14


def test_seeds_still_running_are_averaged_where_they_reached():
    x = np.array([10.0, 20.0, 30.0, 40.0])
    y = np.array([[1.0, 2.0, 3.0, 4.0],
                  [3.0, 4.0, np.nan, np.nan],
                  [5.0, np.nan, np.nan, np.nan]])
    fig = curves_figure({"run": (x, y)}, "x", "y", "t", reference={"random": 0.5})
    (line,) = _mean_lines(fig)
    np.testing.assert_array_equal(line.get_xdata(), x)  # to the longest seed, not cut at the shortest
    np.testing.assert_allclose(line.get_ydata(), [(1 + 3 + 5) / 3, (2 + 4) / 2, 3.0, 4.0])
    assert line.get_label() == "run (3 seeds, 1 to 40)"
    hollow = [ln for ln in fig.axes[0].get_lines() if ln.get_markerfacecolor() == "white"]
    assert len(hollow) == 1 and list(hollow[0].get_xdata()) == [20.0, 30.0, 40.0]


def test_a_curve_every_seed_finished_has_no_hollow_points():
    x = np.arange(3.0)
    fig = curves_figure({"run": (x, np.ones((3, 3)))}, "x", "y", "t")
    assert _mean_lines(fig)[0].get_label() == "run (3 seeds)"
    assert not [ln for ln in fig.axes[0].get_lines() if ln.get_markerfacecolor() == "white"]


def test_reference_labels_stand_apart_and_in_order():
    """Against a hand computation: 797 and 812 at a gap of 40 are spread to 797 and 837, then centred on their mean
    804.5 (784.5 and 824.5); 119.6, far from both, stays on its line."""
    from sb3_robokoop.plots import reference_label_positions

    positions = reference_label_positions([119.6, 797.0, 812.0], gap=40.0)
    np.testing.assert_allclose(positions, [119.6, 784.5, 824.5])
    assert reference_label_positions([100.0, 500.0], gap=40.0) == [100.0, 500.0]
    # 500-520 spread to 500 / 520 / 540, centred on 510: 490 / 510 / 530; 545 is then lifted to 550, 20 above 530
    np.testing.assert_allclose(reference_label_positions([500.0, 510.0, 520.0, 545.0], gap=20.0), [490, 510, 530, 550])


def test_each_seed_is_a_thin_line_and_the_band_is_the_one_given():
    x = np.array([10.0, 20.0, 30.0])
    y = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]])
    low, high = np.array([np.nan, 2.5, 3.5]), np.array([np.nan, 3.5, 4.5])
    fig = curves_figure({"run": (x, y)}, "x", "y", "t", bands={"run": (low, high)})
    seeds = [line for line in fig.axes[0].get_lines() if line.get_label() == "_seed"]
    assert [list(line.get_ydata()) for line in seeds] == [[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]]
    [band] = fig.axes[0].collections
    vertices = band.get_paths()[0].vertices
    assert vertices[:, 1].min() == 2.5 and vertices[:, 1].max() == 4.5 and vertices[:, 0].min() == 20.0  # no band at 10


def test_the_robustness_figure_divides_each_model_by_its_own_unperturbed_return(tmp_path, monkeypatch):
    """Two models at 200 and 400 unperturbed and 100 at the next level: 0.5 and 0.25 of their own, mean 0.375."""
    import json

    from zoo_scripts import model_evaluation, paths

    monkeypatch.setattr(paths, "BENCH", tmp_path)
    levels = {kind: values[:2] for kind, values in model_evaluation.PERTURBATIONS.items()}
    monkeypatch.setattr(model_evaluation, "PERTURBATIONS", levels)
    results = {kind: {"robokoop": [[200.0, 100.0], [400.0, 100.0]]} for kind in levels}
    (tmp_path / "robustness_cartpole-swingup.json").write_text(json.dumps({"results": results, "episodes": 10}))
    captured = {}
    monkeypatch.setattr("sb3_robokoop.plots.robustness_figure",
                        lambda normalised, axes, title: captured.update(normalised=normalised, axes=axes) or curves_figure({}, "", "", ""))
    model_evaluation.plot_robustness("cartpole-swingup")
    np.testing.assert_allclose(captured["normalised"]["rain_density"]["robokoop"].mean(axis=0), [1.0, 0.375])
    assert captured["axes"]["camera_jerk"][1] == ["none", "low\n0.5, 0.75"]  # cartpole's calibrated low level
    assert (tmp_path / "robustness_cartpole-swingup.png").exists()
