"""Report figures: frf.png with units and phase, modes.png naming its ζ floor, history.png labels inside the figure."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from flexsim.plots import history, report


def test_frf_has_units_and_phase_and_recovers_a_known_gain():
    # y = −2 u: H1 = P_yu/P_uu = −2 exactly (to round-off) at every frequency: |H| = 2, phase ±180°
    dt = 1e-3
    time = np.arange(0, 4.0, dt)
    rng = np.random.default_rng(1)
    u = np.cumsum(rng.standard_normal(time.size))
    y = -2.0 * u
    channel = SimpleNamespace(measured=y, simulated=y, unit="rad")
    comparison = SimpleNamespace(channels={"hub_angle": channel}, time=time, modes=[])
    measurement = SimpleNamespace(channels={"hub_torque": SimpleNamespace(role="input", values=u, unit="N m")})
    fig = report.frf_figure(comparison, measurement)
    magnitude, phase = fig.axes
    assert magnitude.get_ylabel() == "|hub_angle/hub_torque|\n[rad/(N m)]"
    assert phase.get_ylabel() == "phase [deg]" and phase.get_xlabel() == "frequency [Hz]"
    f, h = report.frequency_response(time, u, y)
    np.testing.assert_allclose(np.abs(h), 2.0, rtol=1e-12)
    np.testing.assert_allclose(np.abs(np.degrees(np.angle(h))), 180.0, atol=1e-9)


def test_modes_figure_says_where_the_undamped_model_is_drawn():
    modes = [{"model_frequency_hz": 3.8, "model_damping_ratio": 0.0, "identified": True, "data_frequency_hz": 3.79,
              "data_damping_ratio": 0.03, "data_frequency_std": 0.01, "data_damping_std": 0.002}]
    fig = report.modes_figure(modes)
    (ax,) = fig.axes
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "model (eigenvalues); undamped drawn at ζ = 1e-05"
    assert ax.get_lines()[0].get_ydata()[0] == report.ZETA_FLOOR
    assert ax.get_ylabel() == "damping ratio ζ [-]"


def test_history_tick_labels_are_not_cut():
    entries = [{"version": k, "errors": {"hub_angle": {"error_noise": 10.0 / k}},
                "effects": [{"name": n} for n in names]}
               for k, names in enumerate([[], ["kelvin_voigt_damping"], ["kelvin_voigt_damping", "hub_coulomb_friction",
                                                                           "parameter:link.EI"]], start=1)]
    fig = history.figure(entries)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    box = fig.bbox
    (ax,) = fig.axes
    for label in ax.get_xticklabels():
        extent = label.get_window_extent(renderer)
        assert extent.y0 >= box.y0 - 0.5 and extent.x0 >= box.x0 - 0.5 and extent.x1 <= box.x1 + 0.5, label.get_text()
