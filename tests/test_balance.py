"""The per-column water balance (hydro.balance; abm, caputo-abm through Stepper.balance).

Facts: the scheme conserves the storage of eq. (2) in z*, t* (constant D) and of eq. (1) in
the L1 sense, so storage_change = infiltrated - drained + source (+ clipped +
nonconservative) to round-off for every corrector and both surface conditions; the flux
surface is offered exactly R(t); for beta = 2 physical and transformed storage agree; a
column brought to a uniform theta = d has stored d (L^(beta/2) - 0) in z* and d L in z.
"""

import numpy as np
import pytest

import hydro
from hydro import FractalProblem, FractionalProblem, Noise, PowerLaw, Soil, Stepper
from hydro.balance import Balance, trapezoid_weights


def test_trapezoid_weights_integrate_linear_functions_exactly():
    x = np.array([0.0, 0.1, 0.35, 1.0])
    w = trapezoid_weights(x)
    assert w.sum() == pytest.approx(1.0, rel=1e-15)
    assert w @ (3 * x + 1) == pytest.approx(2.5, rel=1e-15)


def test_balance_state_round_trip_and_refusal():
    b = Balance(np.ones(3), np.zeros((3, 2)))
    b.add({"infiltrated": np.array([1.0, 2.0])})
    c = Balance(np.ones(3), np.zeros((3, 2)))
    c.load_state(b.state())
    np.testing.assert_array_equal(c.report(np.ones((3, 2)))["closure"], [2.0, 1.0])
    with pytest.raises(ValueError, match="balance_runoff"):
        c.load_state({k: v for k, v in b.state().items() if k != "balance_runoff"})


@pytest.mark.parametrize("surface", ["value", "flux"])
@pytest.mark.parametrize("corrector", ["solve", "pece", "iterate"])
def test_abm_closes_to_round_off(surface, corrector):
    pb = FractalProblem(L=1.5, D=1.0, alpha=0.7, beta=2.4, a=0.5, rain_duration=0.3, d=0.1,
                        d_rate=0.2, surface_condition=surface)
    dt = 1e-3  # r = D dt*/dz*^2 = 0.15: inside the explicit correctors' limit
    st = Stepper("abm", pb, ncol=2, nz=20, dt=dt, k=[1.0, 0.5], corrector=corrector)
    for t in (0.1, 0.3, 0.45, 0.7):
        st.advance(t)
        b = st.balance()
        assert np.max(b["closure_relative"]) < 1e-10
        assert np.max(np.abs(b["nonconservative"])) < 1e-14  # constant D
    assert b["infiltrated"][0] > 0 and b["drained"][0] < 0  # bottom rising: water enters
    if surface == "flux":
        assert b["offered"][0] == pytest.approx(0.15, rel=1e-12)  # R = a T
        assert b["runoff"][0] == 0.0
    np.testing.assert_allclose(b["storage_change"][1], 0.5 * b["storage_change"][0],
                               rtol=1e-14)  # eq. (8): k scales the column


@pytest.mark.parametrize("surface", ["value", "flux"])
def test_abm_with_noise_keeps_the_noise_as_its_own_term(surface):
    pb = FractalProblem(L=1.0, D=0.5, alpha=1.0, beta=2.0, a=0.5, rain_duration=0.3,
                        surface_condition=surface, soil=Soil(0.0, 0.6))
    st = Stepper("abm", pb, ncol=3, nz=25, dt=1e-3, noise=Noise(1.0, seed=5))
    st.advance(0.8)
    b = st.balance()
    assert np.all(np.abs(b["source"]) > 1e-3)
    assert np.max(b["closure_relative"]) < 1e-10
    assert np.any(b["clipped"] != 0)  # amplitude 1 drives theta below 0 somewhere: clipped


def test_power_law_D_reports_its_nonconservative_term():
    """D(z) = D0 z^-gamma multiplies the Laplacian (not in conservation form): the balance
    closes only with that term, which is then not small."""
    pb = FractalProblem(L=1.0, D=PowerLaw(0.3, 0.5), alpha=1.0, beta=2.0, a=0.5,
                        rain_duration=0.2, surface_condition="flux")
    st = Stepper("abm", pb, nz=40, dt=1e-3)
    st.advance(0.5)
    b = st.balance()
    assert b["closure_relative"][0] < 1e-10
    assert abs(b["nonconservative"][0]) > 1e-3 * b["infiltrated"][0]


@pytest.mark.parametrize("surface", ["value", "flux"])
@pytest.mark.parametrize("alpha,beta,history", [(1.0, 2.0, "fast"), (0.6, 1.5, "fast"),
                                                (0.6, 1.5, "direct"), (0.8, 2.0, "fast")])
def test_caputo_closes_to_round_off(surface, alpha, beta, history):
    pb = FractionalProblem(L=1.0, D=0.5, alpha=alpha, beta=beta, a=0.5, rain_duration=0.3,
                           d=0.1, surface_condition=surface)
    st = Stepper("caputo-abm", pb, ncol=2, nz=30, dt=2e-3, k=[1.0, 2.0], t_end=0.6,
                 history=history)
    for t in (0.2, 0.3, 0.6):
        st.advance(t)
        b = st.balance()
        assert np.max(b["closure_relative"]) < 1e-10
        assert np.max(np.abs(b["nonconservative"])) < 1e-12  # A symmetric, A 1 + c0 + cL = 0
    if surface == "flux":
        assert b["offered"][0] == pytest.approx(0.15, rel=1e-12)


def test_physical_storage_is_the_transformed_one_for_beta_2_and_departs_otherwise():
    """The integral of theta dz equals the integral of theta dz* for beta = 2; for beta = 3
    a column filled to theta = d from the bottom (no rain, no-flux surface) stores d L^1.5
    in z* and d L in z (L = 2), less the bottom node's half cell that held d at t = 0."""
    for beta in (2.0, 3.0):
        d, L = 0.3, 2.0
        pb = FractalProblem(L=L, D=5.0, alpha=1.0, beta=beta, a=0.0, rain_duration=1e-3, d=d)
        st = Stepper("abm", pb, nz=40, dt=5e-3)
        st.advance(20.0)
        b = st.balance()
        assert np.allclose(st.theta, d, atol=1e-9)
        core = st._core
        exact_star = d * (L ** (beta / 2) - core.w[-1])
        exact_phys = d * (L - core.w_phys[-1])
        assert b["storage_change"][0] == pytest.approx(exact_star, rel=1e-8)
        assert b["storage_physical_change"][0] == pytest.approx(exact_phys, rel=1e-8)
        if beta == 2.0:
            assert abs(b["physical_departure"][0]) < 1e-14
        else:
            assert b["physical_departure"][0] == pytest.approx(exact_phys - exact_star,
                                                               rel=1e-8)
        assert b["closure_relative"][0] < 1e-10


def test_backends_without_a_balance_say_so():
    pb = FractalProblem(L=1.0, D=1.0, alpha=1.0, beta=2.0, a=0.5)
    assert Stepper("analytic", pb, nz=10, dt=1e-2).balance() is None
    assert set(hydro.balance.REPORTED) <= set(Stepper("abm", pb, nz=10, dt=1e-2).balance())


# --- runs: summary.json, columns.npz, resume, analysis ------------------------------------
FLUX_HYDRO = """
[scene]
mode = "hydro"
[rain]
periods = [[0.0, 2.0], [0.2, 0.0], [0.4, 1.0], [0.6, 0.0]]
surface = "flux"
[soil]
theta_r = 0.05
theta_s = 0.45
[hydro]
alpha = 0.9
beta = 2.5
D = 0.2
L = 2.0
nz = 16
dt = 0.01
t_end = 1.0
k_sigma = 0.2
noise = 0.1
columns = [2, 2]
[output]
columns_every = 10
checkpoint_interval = 20
"""


def _run(tmp_path, name, **kw):
    from coupling.run.driver import run
    from coupling.scene.files import loads_scene

    return run(loads_scene(FLUX_HYDRO, "flux.toml"), tmp_path / name, **kw)


def test_run_writes_the_balance_and_resumes_it_bit_identically(tmp_path):
    import signal

    a = _run(tmp_path, "a")
    assert a["status"] == "completed"
    wb = a["water_balance"]
    assert wb["surface"] == "flux" and wb["totals"]["closure_relative_max"] < 1e-10
    assert wb["totals"]["runoff"] > 0  # the first burst ponds
    with np.load(tmp_path / "a" / "columns.npz") as c:
        k, t = c["k"], c["t"]
        # the flux surface is offered R(t) per column, times k (eq. 8)
        rain = hydro.Rainfall(((0.0, 2.0), (0.2, 0.0), (0.4, 1.0), (0.6, 0.0)))
        R = np.array([rain.cumulative(x) for x in t])
        np.testing.assert_allclose(c["balance_offered"], R[:, None] * k[None, :], rtol=1e-12,
                                   atol=1e-15)
        assert np.max(np.abs(c["balance_closure"])) < 1e-12
        assert np.all(c["balance_source"][-1] != 0)  # one noise per column
    np.testing.assert_allclose(wb["per_column"]["offered"], 0.6 * k, rtol=1e-12)

    def ctrl_c(step, total, info):
        if step == 40:
            signal.raise_signal(signal.SIGINT)  # to this thread: handled at once

    assert _run(tmp_path, "b", progress=ctrl_c)["status"] == "interrupted"
    b = _run(tmp_path, "b", resume=True)
    assert b["status"] == "completed"
    with np.load(tmp_path / "a" / "columns.npz") as ca, \
            np.load(tmp_path / "b" / "columns.npz") as cb:
        for name in ca.files:
            np.testing.assert_array_equal(ca[name], cb[name], err_msg=name)
    assert a["water_balance"] == b["water_balance"]


def test_analyze_draws_the_water_balance_without_overlapping_text(tmp_path, monkeypatch):
    from helpers.figures import watch_saved_figures

    from coupling.analysis import balance as water_balance
    from coupling.analysis import sections as analysis

    assert _run(tmp_path, "r")["status"] == "completed"
    assert water_balance.section_water_balance in analysis.SECTIONS  # rainslide analyze
    bad = watch_saved_figures(monkeypatch)
    sec = water_balance.section_water_balance(analysis.load_run(tmp_path / "r"), tmp_path)
    assert sec.skipped is None and [p.name for p in sec.figures] == ["water_balance.png",
                                                                   "storm.png"]
    assert not bad, bad
    assert sec.numbers["runoff"] > 0 and sec.numbers["closure_abs_max"] < 1e-12
    assert "runoff" in sec.lines[0] and "departs" in sec.lines[-1]  # beta = 2.5


@pytest.mark.parametrize("surface", ["value", "flux"])
def test_abm_one_column_amounts_are_the_block_amounts_bit_for_bit(surface):
    # the unforced column's balance in Python floats is the numpy rows' one, bit for bit
    from hydro.abm import Core
    from hydro.stepper import column_nodes

    pb = FractalProblem(L=1.5, D=PowerLaw(1.0, 0.3), alpha=0.7, beta=2.4, a=0.5,
                        rain_duration=0.3, d=0.1, d_rate=0.2, surface_condition=surface)
    zstar, z = column_nodes(pb, 20)
    core = Core(pb, zstar, z)
    for i, t1 in enumerate(np.linspace(1e-3, 0.6, 40)):
        old = core.theta
        for top in (True, False):
            new, stages, _, _ = core._try(old, core.tstar, t1, top, slice(None), i % 3, None)
            assert len(stages) == (2 if i % 3 else 1)
            one = core._amounts_one(old, new, stages, top, 0.25)
            block = core._amounts_block(old, new, stages, top, 0.25)
            assert one.shape == block.shape == (7, 1)
            assert one.tobytes() == block.tobytes()
        core.step(t1)
