"""Figures: written as PNG and PDF, labelled, limit lines and funnels where the data say.

Most tests use synthetic results (exact, known internals); one runs a short
real planar simulation and goes through the HDF5 file, as ``coopmanip plot`` does.
"""

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from coopmanip import viz
from coopmanip.io.results import AgentRecord, SimulationResult

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic(kind, n_agents=2, limit=(3.0, 1.25, 1.25), k=3, T=300, duration=3.0, torque_amp=1.0, seed=0):
    """A result with known internals. ``kind``: "adaptive", "ppc" or "none"."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, T)
    n = len(limit)
    agents = []
    for i in range(n_agents):
        tau_cmd = torque_amp * np.sin(np.outer(t, np.arange(1, n + 1)) + i)
        c = {}
        if kind == "adaptive":
            decay = np.exp(-t)[:, None]
            half = 0.5 * 0.1 * np.exp(-t)
            c = {
                "e_p": 0.05 * decay * np.array([1.0, 0.0, -0.5]),
                "e_zeta": np.column_stack((np.cos(half), np.zeros(T), np.sin(half), np.zeros(T))),
                "e_vf": 0.1 * decay * np.sin(np.outer(t, np.arange(1, k + 1))),
                "u": rng.normal(size=(T, k)),
                "theta_hat": 1.0 + 0.1 * np.exp(-t)[:, None] * np.ones((T, 10)),
                "theta_O_hat": 2.0 + 0.2 * np.exp(-t)[:, None] * np.ones((T, 10)),
                "d_hat": 0.3 * (1 - np.exp(-t))[:, None] * np.ones((T, k)),
                "d_O_hat": 0.4 * (1 - np.exp(-t))[:, None] * np.ones((T, k)),
            }
        elif kind == "ppc":
            rho_s = 0.1 * np.exp(-0.5 * t)[:, None] * np.ones(k) + 0.01 * (1 + np.arange(k))
            rho_v = 1.0 * np.exp(-0.5 * t)[:, None] * np.ones(k) + 0.05
            c = {
                "e_s": 0.6 * rho_s * np.cos(np.outer(t, np.ones(k)) + np.arange(k)),
                "rho_s": rho_s,
                "e_v": -0.5 * rho_v * np.sin(3 * np.outer(t, np.ones(k))),
                "rho_v": rho_v,
                "v_r": np.zeros((T, k)),
                "u": np.zeros((T, k)),
            }
        agents.append(
            AgentRecord(
                np.zeros((T, n)),
                np.zeros((T, n)),
                tau_cmd,
                np.clip(tau_cmd, -np.asarray(limit), np.asarray(limit)),
                np.zeros((T, 6)),
                c,
                {
                    "robot": "synthetic",
                    "torque_limit": np.asarray(limit, dtype=float),
                    "urdf_effort_limit": np.asarray(limit, dtype=float),
                },
            )
        )
    p = np.column_stack((0.3 + 0.01 * np.sin(t), np.zeros(T), 0.15 + 0.01 * np.cos(t)))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    return SimulationResult(
        t,
        p,
        quat,
        np.zeros((T, 6)),
        p + 0.001,
        quat,
        np.zeros((T, 6)),
        agents,
        np.zeros((T, 6 * n_agents)),
        np.zeros(T),
    )


def visible_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def limit_values(ax):
    return sorted(
        {round(float(y), 9) for ln in ax.get_lines() if ln.get_gid() == "torque_limit" for y in ln.get_ydata()}
    )


def check_files(files, stems):
    names = sorted(f.name for f in files)
    assert names == sorted(f"{s}.{ext}" for s in stems for ext in ("png", "pdf"))
    for f in files:
        data = f.read_bytes()
        if f.suffix == ".png":
            assert data.startswith(PNG_MAGIC)
            img = imread(f)
            assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
            assert (img[..., :3] < 0.9).any(axis=2).mean() > 0.01  # something is drawn
        else:
            assert data.startswith(b"%PDF") and b"%%EOF" in data[-64:]
    assert not [p for p in files[0].parent.iterdir() if p.name.endswith(".tmp")]


def all_makers():
    ad, pp = synthetic("adaptive"), synthetic("ppc")
    ad6 = synthetic("adaptive", n_agents=4, limit=(150.0,) * 6, k=6, torque_amp=60.0)
    pp6 = synthetic("ppc", n_agents=4, limit=(150.0,) * 6, k=6)
    return {
        "adaptive": viz.make_adaptive_figures(ad6),
        "ppc": viz.make_ppc_figures(
            pp6, earlier=synthetic("ppc", n_agents=4, limit=(150.0,) * 6, k=6, T=50, duration=0.5)
        ),
        "earlier": viz.make_earlier_torque_figure(pp6, t_max=0.1),
        "exp_adaptive": viz.make_experiment_figures(ad, "adaptive"),
        "exp_ppc": viz.make_experiment_figures(pp, "ppc"),
        "generic": viz.make_generic_figures(ad),
    }


def test_files_are_png_and_pdf(tmp_path):
    ad = synthetic("adaptive", n_agents=2, limit=(150.0,) * 3, k=3, torque_amp=60.0, T=100)
    files = viz.adaptive_figures(ad, tmp_path, "sim_adaptive")
    check_files(files, ["sim_adaptive_errors", "sim_adaptive_adaptation", "sim_adaptive_torques"])
    assert [f.suffix for f in files] == [".png", ".pdf"] * 3
    files = viz.earlier_torque_figure(ad, tmp_path / "sub", "earlier")
    check_files(files, ["earlier_earlier_torques"])


def test_every_axes_is_labelled_with_units_and_every_figure_has_a_legend():
    for group, figs in all_makers().items():
        for name, fig in figs.items():
            axes = visible_axes(fig)
            assert axes, (group, name)
            for ax in axes:
                where = (group, name, ax.get_title())
                assert ax.get_xlabel() == "time t [s]", where
                ylab = ax.get_ylabel()
                assert ylab and "[" in ylab and ylab.rstrip().endswith("]"), where
            legends = [ax.get_legend() for ax in axes if ax.get_legend() is not None] + list(fig.legends)
            assert legends and all(len(lg.get_texts()) > 0 for lg in legends), (group, name)
            assert fig.get_suptitle(), (group, name)


def test_torque_limit_lines_are_at_the_attribute_value():
    # Per-joint limits of the planar arms: one pair of lines per distinct value.
    figs = viz.make_experiment_figures(synthetic("adaptive", torque_amp=0.8), "adaptive")
    axes = visible_axes(figs["torques"])
    assert len(axes) == 2
    for ax in axes:
        assert limit_values(ax) == [-3.0, -1.25, 1.25, 3.0]
        assert ax.get_ylim()[1] >= 3.0  # limits in view: the torques use > 20 % of them
    # Not hard-coded: another limit, another line.
    for fig in (
        viz.make_ppc_figures(synthetic("ppc", limit=(7.5, 7.5)))["torques"],
        viz.make_earlier_torque_figure(synthetic("ppc", limit=(7.5, 7.5)))["earlier_torques"],
    ):
        for ax in visible_axes(fig):
            assert limit_values(ax) == [-7.5, 7.5]
    # Earlier PPC figure: 150 N m, time axis [0, t_max], commanded torques above the limit reported.
    r = synthetic("ppc", n_agents=4, limit=(150.0,) * 6, T=3001, duration=3.0, torque_amp=20.0)
    for a in r.agents:
        a.tau_cmd[:3, 1] = -201.0  # the earlier PPC's initial peak
    fig = viz.make_earlier_torque_figure(r, t_max=0.01)["earlier_torques"]
    for i, ax in enumerate(visible_axes(fig)):
        assert limit_values(ax) == [-150.0, 150.0]
        x0, x1 = ax.get_xlim()
        assert x0 < 0.0 <= 0.01 < x1 < 0.011
        drawn = max(
            float(np.max(ln.get_xdata()))
            for ln in ax.get_lines()
            if ln.get_gid() != "torque_limit" and len(ln.get_xdata()) > 2
        )
        assert drawn <= 0.01 + 1e-12
        assert "above the limit in 3 of 11 samples" in ax.get_title()


def test_small_torques_put_the_limit_off_scale_but_still_draw_it():
    fig = viz.make_adaptive_figures(synthetic("adaptive", limit=(150.0,) * 3, torque_amp=5.0))["torques"]
    for ax in visible_axes(fig):
        assert limit_values(ax) == [-150.0, 150.0]
        assert ax.get_ylim()[1] < 10.0 and "off scale" in ax.get_title()


@pytest.mark.parametrize("k", [3, 6])
def test_funnels_are_drawn_at_plus_minus_rho(k):
    r = synthetic("ppc", k=k, limit=(1.0,) * k)
    figs = viz.make_ppc_figures(r)
    c = r.agents[0].controller
    for name, e_key, r_key in (("pose_errors", "e_s", "rho_s"), ("velocity_errors", "e_v", "rho_v")):
        axes = visible_axes(figs[name])
        assert len(axes) == k
        for j, ax in enumerate(axes):
            by_gid = {ln.get_gid(): ln for ln in ax.get_lines() if ln.get_gid()}
            np.testing.assert_array_equal(by_gid["funnel_upper"].get_ydata(), c[r_key][:, j])
            np.testing.assert_array_equal(by_gid["funnel_lower"].get_ydata(), -c[r_key][:, j])
            (band,) = [col for col in ax.collections if col.get_gid() == "funnel_band"]
            y = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
            assert np.isclose(y.max(), c[r_key][:, j].max()) and np.isclose(y.min(), -c[r_key][:, j].max())
            errs = [ln for ln in ax.get_lines() if ln.get_label().startswith("$e_")]
            np.testing.assert_array_equal(errs[0].get_ydata(), c[e_key][:, j])
    # Units per coordinate: positions in m, angles in rad, twists in m/s and rad/s.
    units = [ax.get_ylabel().split("[")[-1] for ax in visible_axes(figs["pose_errors"])]
    assert units == (["m]"] * 3 + ["rad]"] * 3 if k == 6 else ["m]", "m]", "rad]"])
    units = [ax.get_ylabel().split("[")[-1] for ax in visible_axes(figs["velocity_errors"])]
    assert units == (["m/s]"] * 3 + ["rad/s]"] * 3 if k == 6 else ["m/s]", "m/s]", "rad/s]"])


def test_earlier_ppc_is_overlaid_in_another_colour():
    r, earlier = synthetic("ppc", k=6, limit=(1.0,)), synthetic("ppc", k=6, limit=(1.0,), T=80, duration=0.8, seed=1)
    earlier.agents[0].controller["e_s"] *= 0.5
    fig = viz.make_ppc_figures(r, earlier=earlier)["pose_errors"]
    for j, ax in enumerate(visible_axes(fig)):
        mine = [ln for ln in ax.get_lines() if ln.get_gid() == "agent0"]
        theirs = [ln for ln in ax.get_lines() if "earlier PPC" in ln.get_label() and ln.get_label().startswith("$e_")]
        assert len(mine) == 1 and len(theirs) == 1
        np.testing.assert_array_equal(theirs[0].get_ydata(), earlier.agents[0].controller["e_s"][:, j])
        np.testing.assert_array_equal(theirs[0].get_xdata(), earlier.time)
        assert mine[0].get_color() != theirs[0].get_color()
        # Same funnel functions: the earlier run's funnel is not drawn twice.
        assert not [ln for ln in ax.get_lines() if ln.get_gid() == "funnel_upper_earlier"]
    assert any("earlier" in t.get_text() for lg in fig.legends for t in lg.get_texts())


def test_adaptive_errors_have_a_zoomed_inset_of_the_late_part():
    r = synthetic("adaptive", k=6, limit=(150.0,) * 6)
    fig = viz.make_adaptive_figures(r)["errors"]
    axes = visible_axes(fig)
    assert [ax.get_ylabel() for ax in axes][:3] == [r"$e_p$ [m]", r"$e_\varphi$ [-]", r"$\|e_\varepsilon\|$ [-]"]
    for ax in axes:
        (ins,) = [a for a in ax.child_axes if a.get_gid() == "zoom_inset"]
        x0, x1 = ins.get_xlim()
        assert x0 >= 0.74 * r.time[-1] and x1 == pytest.approx(r.time[-1])
        late = r.time >= x0
        for ln in ins.get_lines():
            assert np.all(ln.get_xdata() >= x0)
        lo, hi = ins.get_ylim()
        y = np.concatenate([ln.get_ydata() for ln in ins.get_lines()])
        assert lo <= y.min() and y.max() <= hi and late.sum() > 10


def test_adaptation_norms_with_and_without_true_parameters():
    r = synthetic("adaptive", k=3)
    tp = {"theta_i": [np.ones(10), np.ones(10)], "theta_O": np.full(10, 2.0), "dbar_i": 0.3, "dbar_O": [0.4] * 3}
    fig = viz.make_adaptive_figures(r, true_params=tp)["adaptation"]
    a_theta, a_d = visible_axes(fig)
    lines = {ln.get_label(): ln.get_ydata() for ln in a_theta.get_lines()}
    expected = np.linalg.norm(r.agents[1].controller["theta_hat"] - 1.0, axis=1)
    np.testing.assert_allclose(lines[r"$\|\hat\vartheta_1 - \vartheta_1\|$"], expected)
    assert "adaptation error norms" in a_theta.get_title()
    lines = {ln.get_label(): ln.get_ydata() for ln in a_d.get_lines()}
    np.testing.assert_allclose(
        lines[r"$\|\hat d_O - \bar d_O\|$ (agent 0)"], np.linalg.norm(r.agents[0].controller["d_O_hat"] - 0.4, axis=1)
    )
    # Without the truth, the estimates' norms, and the title says so.
    a_theta, _ = visible_axes(viz.make_adaptive_figures(r)["adaptation"])
    lines = {ln.get_label(): ln.get_ydata() for ln in a_theta.get_lines()}
    np.testing.assert_allclose(
        lines[r"$\|\hat\vartheta_0\|$"], np.linalg.norm(r.agents[0].controller["theta_hat"], axis=1)
    )
    assert "true values not given" in a_theta.get_title()
    with pytest.raises(ValueError, match="one entry per agent"):
        viz.make_adaptive_figures(r, true_params={"theta_i": [np.ones(10)]})
    with pytest.raises(ValueError, match="unknown keys"):
        viz.make_adaptive_figures(r, true_params={"theta": 1.0})


def test_wrong_controller_is_refused():
    with pytest.raises(ValueError, match="internals"):
        viz.make_ppc_figures(synthetic("adaptive"))
    with pytest.raises(ValueError, match="adaptive' or 'ppc"):
        viz.make_experiment_figures(synthetic("ppc"), "pid")


def test_thinning_keeps_torque_peaks():
    r = synthetic("none", n_agents=1, limit=(150.0,), T=40001, duration=40.0, torque_amp=1.0)
    r.agents[0].tau_cmd[12345, 0] = 140.0
    fig = viz.make_generic_figures(r)["torques"]
    (ax,) = visible_axes(fig)
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == "joint 1"]
    assert len(ln.get_ydata()) <= viz.style._MAX_POINTS + 20
    assert ln.get_ydata().max() == 140.0


def test_generic_figures_without_a_desired_trajectory(tmp_path):
    r = synthetic("none", n_agents=1, limit=(5.0, 5.0))
    r.desired_position[:] = np.nan
    r.desired_quat_wxyz[:] = np.nan
    files = viz.generic_figures(r, tmp_path, "plain")
    check_files(files, ["plain_pose", "plain_internal_wrench", "plain_joints", "plain_torques"])


def test_real_planar_run_through_hdf5(tmp_path):
    """Short adaptive run of the two planar arms, saved and loaded; generic figures dispatch on its internals."""
    from coopmanip.control.adaptive import AdaptiveController, AdaptiveGains
    from coopmanip.control.base import AgentContext
    from coopmanip.conventions import rpy_from_matrix
    from coopmanip.models.grasp import LoadDistribution
    from coopmanip.models.layouts import two_planar_widowx
    from coopmanip.models.trajectory import ConstantPose
    from coopmanip.sim.config import SimulationConfig
    from coopmanip.sim.plant import build_plant, consistent_state
    from coopmanip.sim.runner import simulate

    L = two_planar_widowx()
    offs = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1, 1], [0.75, 0.25], offs)
    plant = build_plant(L.arms, L.grasps, L.obj)
    q0, v0 = consistent_state(plant, L.X_WO)
    traj = ConstantPose(L.X_WO.translation + [0.01, 0.0, 0.01], rpy_from_matrix(L.X_WO.rotation) + [0, 0.05, 0])
    gains = AdaptiveGains(k_p=5, k_zeta=5, K_v=[3.5, 0.5, 0.5])
    ctrls = [
        AdaptiveController(AgentContext(i, a, g, offs, dist, L.obj, trajectory=traj), gains)
        for i, (a, g) in enumerate(zip(L.arms, L.grasps))
    ]
    r = simulate(plant, ctrls, q0, v0, SimulationConfig(0.3, log_every=5), trajectory=traj, distribution=dist)
    r = SimulationResult.load(r.save(tmp_path / "run.h5"))
    files = viz.generic_figures(r, tmp_path / "figs", "run")
    check_files(
        files,
        [
            "run_pose",
            "run_internal_wrench",
            "run_joints",
            "run_torques",
            "run_adaptive_errors",
            "run_adaptive_adaptation",
        ],
    )
    # The experiment's limits 3 / 1.25 / 1.25 N m come from the run's attributes.
    figs = viz.make_experiment_figures(r, "adaptive")
    for ax in visible_axes(figs["torques"]):
        assert limit_values(ax) == [-3.0, -1.25, 1.25, 3.0]
    # Planar view: position errors x and z only, the pitch component of e_eps, three twist components.
    ax_p, _, ax_eps, ax_v = visible_axes(figs["errors"])
    assert [ln.get_label() for ln in ax_p.get_lines() if ln.get_gid() == "agent0"] == ["$e_{p,x}$", "$e_{p,z}$"]
    np.testing.assert_array_equal(ax_eps.get_lines()[0].get_ydata(), r.agents[0].controller["e_zeta"][:, 2])
    assert len([ln for ln in ax_v.get_lines() if ln.get_gid() == "agent0"]) == 3
    assert len([ln for ln in ax_v.get_lines() if ln.get_gid() == "agent1"]) == 3  # every agent drawn
    # Only what the planar task (x, z, pitch) moves: no flat y, roll or yaw, y-force or x/z-moment panel,
    # in every family, the generic one included.
    assert r.attrs["task_coordinates"] == "x,z,pitch"
    ax_p = visible_axes(viz.make_adaptive_figures(r)["errors"])[0]
    assert [ln.get_label() for ln in ax_p.get_lines() if ln.get_gid() == "agent0"] == ["$e_{p,x}$", "$e_{p,z}$"]
    titles = [ax.get_title() for ax in visible_axes(viz.make_generic_figures(r)["pose"])]
    assert titles == [
        "(a) position $x$",
        r"(b) pitch $\theta$",
        "(c) position $z$",
        "(d) position error",
        "(e) orientation error",
    ]
    wrench = visible_axes(viz.make_internal_wrench_figure(r))
    forces, moments = wrench[:2], wrench[2:]
    assert all(
        [ln.get_label() for ln in ax.get_lines()] == [f"$f_{{int,{i},x}}$", f"$f_{{int,{i},z}}$"]
        for i, ax in enumerate(forces)
    )
    assert all([ln.get_label() for ln in ax.get_lines()] == [f"$m_{{int,{i},y}}$"] for i, ax in enumerate(moments))


def test_no_pyplot_and_no_printing(tmp_path):
    code = (
        "import sys, io, contextlib\n"
        "sys.path.insert(0, %r)\n"
        "from test_plots import synthetic\n"
        "from coopmanip import viz\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    figs = viz.make_adaptive_figures(synthetic('adaptive', T=50))\n"
        "    figs.update(viz.make_ppc_figures(synthetic('ppc', T=50)))\n"
        "    viz.save_figures({'torques': figs['torques']}, %r, 'x')\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'\n"
        "assert buf.getvalue() == '', buf.getvalue()\n"
    ) % (str(__import__("pathlib").Path(__file__).parent), str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""


def test_scenario_figures_follow_the_scenario(tmp_path, monkeypatch):
    from pathlib import Path

    # Which figures, not how they look (drawn above): skip the rendering.
    monkeypatch.setattr(
        viz.style,
        "save_figures",
        lambda figs, outdir, prefix="", **kw: [
            Path(outdir) / f"{prefix}_{n}.{ext}" for n in figs for ext in ("png", "pdf")
        ],
    )

    def scn(figures, kind):
        return dict(name="s", family=figures, controller=kind)

    ad, pp = synthetic("adaptive", T=40), synthetic("ppc", T=40)
    stems = lambda files: sorted({f.stem for f in files})  # noqa: E731
    assert viz.scenario_figures(ad, tmp_path, **scn("none", "adaptive")) == []
    state = ["s_internal_wrench", "s_joints", "s_pose"]  # in every set
    assert stems(viz.scenario_figures(ad, tmp_path / "a", **scn("auto", "adaptive"))) == sorted(
        ["s_adaptation", "s_errors", "s_torques", *state]
    )
    assert stems(viz.scenario_figures(pp, tmp_path / "b", **scn("experiment", "ppc"))) == sorted(
        ["s_errors", "s_torques", *state]
    )
    # Truth of the wrong size: drawn anyway, with the estimates' norms.
    files = viz.scenario_figures(ad, tmp_path / "c", **scn("adaptive", "adaptive"), true_params={"theta_O": np.ones(3)})
    assert len(files) == 12
    # Asked for PPC figures of an adaptive run: the generic set.
    assert "s_pose" in stems(viz.scenario_figures(ad, tmp_path / "d", **scn("ppc", "adaptive")))
