"""Tests of twip.linearization: OLQP against closed forms, the Jacobian and optimality."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

import twip.linearization as linearization
from twip.exceptions import ParameterError, TwipError
from twip.linearization import (
    LINEARIZATION_METHODS,
    PitchLinearization,
    continuous_cos_slope,
    continuous_shrink_factor,
    continuous_sin_slope,
    jacobian_linearization,
    optimal_linearization,
    sample_offsets,
)

#: Axle-to-CoM distance of Table I in [m].
L: float = 0.5


def sampled_cost(f, x_c: float, radius: float, samples: int, slope: float, weights=None):
    """Sampled squared error of the affine model f(x_c) + slope·(x − x_c)."""
    offsets = sample_offsets(radius, samples)
    points = x_c + offsets
    w = np.ones_like(points) if weights is None else weights(points)
    residual = f(np.array([x_c]))[0] + slope * offsets - f(points)
    return float(np.dot(w, residual**2))


def lstsq_slope(f, x_c: float, radius: float, samples: int, weights=None) -> float:
    """Slope from an independent weighted least squares on f(x) − f(x_c) ≈ a·(x − x_c)."""
    offsets = sample_offsets(radius, samples)
    points = x_c + offsets
    w = np.ones_like(points) if weights is None else weights(points)
    root_w = np.sqrt(w)
    rhs = root_w * (f(points) - f(np.array([x_c]))[0])
    (slope,), *_ = np.linalg.lstsq((root_w * offsets)[:, np.newaxis], rhs, rcond=None)
    return float(slope)


def cubic(x):
    """A cubic with all four coefficients nonzero."""
    return 0.7 * x**3 - 1.2 * x**2 + 0.5 * x - 2.0


# --- continuous closed forms ---------------------------------------------------------
@pytest.mark.parametrize("x_c", [-1.3, 0.0, 0.1, 0.8, 2.5])
@pytest.mark.parametrize("radius", [0.05, 0.2, 0.7, 1.5])
def test_closed_forms_match_quadrature(x_c: float, radius: float) -> None:
    """The sin/cos closed forms equal ∫(f − f(x_c))δ dδ / ∫δ² dδ computed by quadrature."""
    for closed_form, f in (
        (continuous_sin_slope, lambda x: L * math.sin(x)),
        (continuous_cos_slope, lambda x: L * math.cos(x)),
    ):
        # Each half separately: the odd part can make the whole integral exactly 0.
        numerator = sum(
            quad(lambda d, f=f: (f(x_c + d) - f(x_c)) * d, lo, hi, epsabs=0.0, epsrel=1e-13)[0]
            for lo, hi in ((-radius, 0.0), (0.0, radius))
        )
        expected = numerator / (2.0 * radius**3 / 3.0)
        assert closed_form(x_c, radius, L) == pytest.approx(expected, rel=1e-11, abs=1e-14)


def test_shrink_factor_against_high_precision() -> None:
    """3(sin r − r cos r)/r³ is accurate to a few ulps, also where its direct form cancels."""
    mpmath = pytest.importorskip("mpmath")
    with mpmath.workdps(50):
        for r in (1e-8, 1e-4, 1e-2, 0.2, 0.5, 0.999, 1.0, 1.5, 3.0):
            big = mpmath.mpf(r)
            exact = float(3 * (mpmath.sin(big) - big * mpmath.cos(big)) / big**3)
            assert continuous_shrink_factor(r) == pytest.approx(exact, rel=1e-15)


def test_shrink_factor_series() -> None:
    """The continuous factor is 1 − r²/10 + r⁴/280 + O(r⁶), so it tends to the Jacobian's 1."""
    for r in (1e-3, 1e-2, 0.05):
        assert continuous_shrink_factor(r) == pytest.approx(
            1.0 - r**2 / 10.0 + r**4 / 280.0, abs=r**6 / 15120.0 * 1.01 + 2e-16
        )


# --- sampled OLQP tends to the continuous one -----------------------------------------
@pytest.mark.parametrize("kind", ["sin", "cos"])
@pytest.mark.parametrize(("x_c", "radius"), [(0.3, 0.2), (-0.9, 0.5), (1.2, 0.05)])
def test_sampled_tends_to_continuous(kind: str, x_c: float, radius: float) -> None:
    """The sampled slope converges to the closed form at the predicted first-order rate.

    The grid sums are the trapezoid rule plus half of each endpoint value, so with
    h = 2r/(n − 1) both sums carry an O(h) endpoint bias and, with κ the continuous
    factor, a_n − a = a/κ · 3(sin r − κ r)/(r (n − 1)) + O(n⁻²). The tolerance on the
    scaled error (n − 1)(a_n − a)/C is therefore 2/(n − 1) (the observed O(n⁻²) term
    is about 0.7/(n − 1)).
    """
    if kind == "sin":
        f, closed = (lambda x: L * np.sin(x)), continuous_sin_slope(x_c, radius, L)
        jac = L * math.cos(x_c)
    else:
        f, closed = (lambda x: L * np.cos(x)), continuous_cos_slope(x_c, radius, L)
        jac = -L * math.sin(x_c)
    kappa = continuous_shrink_factor(radius)
    leading = jac * 3.0 * (math.sin(radius) - kappa * radius) / radius
    errors = []
    for n in (11, 41, 161, 641, 2561):
        _, slope = optimal_linearization(f, x_c, radius, n)
        errors.append(abs(slope - closed))
        assert (n - 1) * (slope - closed) / leading == pytest.approx(1.0, abs=2.0 / (n - 1))
    assert all(later < earlier for earlier, later in itertools.pairwise(errors))
    assert errors[-1] < 1e-4 * abs(jac)


# --- tends to the Jacobian as the region shrinks ------------------------------------------
@pytest.mark.parametrize(
    ("f", "derivative", "third_bound"),
    [
        (lambda x: L * np.sin(x), lambda x: L * math.cos(x), lambda x, r: L),
        (lambda x: L * np.cos(x), lambda x: -L * math.sin(x), lambda x, r: L),
        (np.exp, math.exp, lambda x, r: math.exp(x + r)),
        (cubic, lambda x: 2.1 * x**2 - 2.4 * x + 0.5, lambda x, r: 4.2),
    ],
    ids=["L_sin", "L_cos", "exp", "cubic"],
)
@pytest.mark.parametrize("x_c", [-0.7, 0.0, 0.4])
def test_tends_to_jacobian(f, derivative, third_bound, x_c: float) -> None:
    """|a*(r) − f'(x_c)| ≤ max|f'''| r²/6 (the δ² term cancels on the symmetric grid)."""
    exact = derivative(x_c)
    for radius in (0.3, 0.1, 1e-2, 1e-3, 1e-4):
        _, slope = optimal_linearization(f, x_c, radius, 41)
        rounding = 1e-14 * (1.0 + abs(float(f(np.array([x_c]))[0]))) / radius
        assert abs(slope - exact) <= third_bound(x_c, radius) * radius**2 / 6.0 + rounding
    _, tiny = optimal_linearization(f, x_c, 1e-5, 41)
    _, jac = jacobian_linearization(f, x_c)
    assert tiny == pytest.approx(jac, abs=1e-8)


def test_pitch_kappa_bounds() -> None:
    """For sin on the grid, 1 − r²/6 ≤ κ ≤ 1 (from δ − δ³/6 ≤ sin δ ≤ δ), so κ → 1."""
    for radius in (0.5, 0.2, 0.05, 1e-3):
        kappa = PitchLinearization(L, radius=radius).kappa
        assert 1.0 - radius**2 / 6.0 <= kappa <= 1.0


# --- exactness and optimality -------------------------------------------------------
@pytest.mark.parametrize("f", [np.sin, np.exp, cubic, lambda x: 0.5 * np.cos(x)])
@pytest.mark.parametrize("x_c", [-2.0, 0.0, 0.37])
def test_exact_at_operating_point(f, x_c: float) -> None:
    """The returned value is f(x_c) exactly, so the affine model passes through (x_c, f(x_c))."""
    value, _ = optimal_linearization(f, x_c, 0.3, 17)
    assert value == float(f(np.array([x_c]))[0])
    value_jac, _ = jacobian_linearization(f, x_c)
    assert value_jac == value


@pytest.mark.parametrize(
    "f",
    [lambda x: L * np.sin(x), lambda x: L * np.cos(x), np.exp, cubic],
    ids=["L_sin", "L_cos", "exp", "cubic"],
)
@pytest.mark.parametrize("samples", [2, 8, 41])
def test_optimal_slope_has_least_sampled_error(f, samples: int) -> None:
    """J(a*) is below J(Jacobian slope) and J(a* + ε) − J(a*) = ε² Σδ² (no linear term)."""
    x_c, radius = 0.1, 0.4
    _, a_star = optimal_linearization(f, x_c, radius, samples)
    _, a_jac = jacobian_linearization(f, x_c)
    cost = sampled_cost(f, x_c, radius, samples, a_star)
    assert cost < sampled_cost(f, x_c, radius, samples, a_jac)
    offsets = sample_offsets(radius, samples)
    curvature = float(np.dot(offsets, offsets))
    for eps in (-1e-1, -1e-3, 1e-4, 1e-2, 0.5):
        perturbed = sampled_cost(f, x_c, radius, samples, a_star + eps)
        assert perturbed > cost
        assert perturbed - cost == pytest.approx(eps**2 * curvature, rel=1e-6)


@pytest.mark.parametrize(
    "f", [np.exp, cubic, np.sin, lambda x: np.sqrt(x + 2.0)], ids=["exp", "cubic", "sin", "sqrt"]
)
@pytest.mark.parametrize("samples", [2, 5, 40, 41])
def test_general_function_matches_lstsq(f, samples: int) -> None:
    """The KKT solution equals an independent least squares for a general function."""
    expected = lstsq_slope(f, 0.6, 0.9, samples)
    assert optimal_linearization(f, 0.6, 0.9, samples)[1] == pytest.approx(expected, rel=1e-12)


def test_cubic_slope_closed_form() -> None:
    """For c₃x³ + …, a* = f'(x_c) + c₃ Σδ⁴ / Σδ² (the quadratic term cancels by symmetry)."""
    x_c, radius = -0.4, 0.6
    offsets = sample_offsets(radius, 23)
    expected = 2.1 * x_c**2 - 2.4 * x_c + 0.5 + 0.7 * np.sum(offsets**4) / np.sum(offsets**2)
    assert optimal_linearization(cubic, x_c, radius, 23)[1] == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("samples", [2, 3, 10, 41])
@pytest.mark.parametrize("radius", [1e-4, 0.2, 50.0])
def test_affine_and_quadratic_functions_give_exact_slope(samples: int, radius: float) -> None:
    """An affine f gets its exact slope (also weighted); a quadratic gets f'(x_c).

    The only error is the rounding of f(x_i) − f(x_c) ≈ ε|f|, amplified by 1/r in the
    slope, hence the relative tolerance 1e-14/r + 1e-12.
    """
    rel = 1e-14 / radius + 1e-12
    _, slope = optimal_linearization(lambda x: 2.5 * x - 1.0, 0.3, radius, samples)
    assert slope == pytest.approx(2.5, rel=rel)
    _, slope = optimal_linearization(
        lambda x: -3.0 * x + 4.0, 0.3, radius, samples, weights=lambda x: 1.0 + x**2
    )
    assert slope == pytest.approx(-3.0, rel=rel)
    _, slope = optimal_linearization(lambda x: 2.0 * x**2 + x, 0.3, radius, samples)
    assert slope == pytest.approx(2.0 * 2.0 * 0.3 + 1.0, rel=rel)


# --- weights ------------------------------------------------------------------------
def test_constant_weights_change_nothing() -> None:
    """A constant weight scales the cost and leaves the slope unchanged."""
    plain = optimal_linearization(np.exp, 0.2, 0.5, 21)
    weighted = optimal_linearization(np.exp, 0.2, 0.5, 21, weights=lambda x: np.full_like(x, 7.0))
    assert weighted[0] == plain[0]
    assert weighted[1] == pytest.approx(plain[1], rel=1e-14)


def test_weighted_region() -> None:
    """A triangular weight gives Σwδ(f − f_c)/Σwδ² and the least weighted sampled error."""
    x_c, radius, samples = 0.2, 0.5, 21

    def triangle(x):
        return 1.0 - np.abs(x - x_c) / (1.01 * radius)

    _, slope = optimal_linearization(np.exp, x_c, radius, samples, weights=triangle)
    assert slope == pytest.approx(lstsq_slope(np.exp, x_c, radius, samples, triangle), rel=1e-12)
    plain = optimal_linearization(np.exp, x_c, radius, samples)[1]
    assert slope != pytest.approx(plain, rel=1e-6)
    cost = sampled_cost(np.exp, x_c, radius, samples, slope, triangle)
    assert cost < sampled_cost(np.exp, x_c, radius, samples, plain, triangle)


# --- Jacobian -----------------------------------------------------------------------
@pytest.mark.parametrize("x_c", [-1.0, 0.0, 0.5])
def test_jacobian_linearization_central_difference(x_c: float) -> None:
    """The central difference matches analytic derivatives to its h² and ε/h error."""
    for f, derivative in ((np.sin, math.cos), (np.exp, math.exp), (cubic, None)):
        value, slope = jacobian_linearization(f, x_c)
        assert value == float(f(np.array([x_c]))[0])
        exact = derivative(x_c) if derivative else 2.1 * x_c**2 - 2.4 * x_c + 0.5
        assert slope == pytest.approx(exact, abs=1e-9)
    _, coarse = jacobian_linearization(np.sin, x_c, step=1e-3)
    assert abs(coarse - math.cos(x_c)) <= 1e-3**2 / 6.0 + 1e-12  # h² max|sin'''| / 6


# --- sampling grid ------------------------------------------------------------------
@pytest.mark.parametrize("samples", [2, 3, 4, 41, 100])
def test_sample_offsets_grid(samples: int) -> None:
    """The grid is uniform on [−r, r], includes both ends and is exactly antisymmetric."""
    offsets = sample_offsets(0.2, samples)
    assert offsets.shape == (samples,)
    assert offsets[0] == -0.2
    assert offsets[-1] == 0.2
    np.testing.assert_array_equal(offsets, -offsets[::-1])
    np.testing.assert_allclose(np.diff(offsets), 0.4 / (samples - 1), rtol=1e-12)
    if samples % 2:
        assert offsets[samples // 2] == 0.0


# --- PitchLinearization ---------------------------------------------------------------
@pytest.mark.parametrize("phi_c", [-1.2, -0.1, 0.0, 0.1, 0.35, math.pi / 2, 3.0])
@pytest.mark.parametrize(("radius", "samples"), [(0.2, 41), (0.2, 40), (0.05, 7), (0.6, 2)])
def test_pitch_linearization_matches_olqp(phi_c: float, radius: float, samples: int) -> None:
    """gains(φ_c) equals optimal_linearization of L cos and L sin to 1e-12 m/rad."""
    pitch = PitchLinearization(L, radius=radius, samples=samples)
    a_star, b_star = pitch.gains(phi_c)
    _, a_ref = optimal_linearization(lambda x: L * np.cos(x), phi_c, radius, samples)
    _, b_ref = optimal_linearization(lambda x: L * np.sin(x), phi_c, radius, samples)
    assert abs(a_star - a_ref) <= 1e-12
    assert abs(b_star - b_ref) <= 1e-12


@settings(max_examples=200, deadline=None)
@given(
    phi_c=st.floats(-math.pi, math.pi),
    radius=st.floats(1e-2, 1.0),
    samples=st.integers(2, 200),
    axle_to_com=st.floats(0.05, 2.0),
)
def test_pitch_linearization_matches_olqp_property(
    phi_c: float, radius: float, samples: int, axle_to_com: float
) -> None:
    """For any pitch, region, grid size and L, gains agree with OLQP to 1e-12 m/rad."""
    pitch = PitchLinearization(axle_to_com, radius=radius, samples=samples)
    a_star, b_star = pitch.gains(phi_c)
    _, a_ref = optimal_linearization(lambda x: axle_to_com * np.cos(x), phi_c, radius, samples)
    _, b_ref = optimal_linearization(lambda x: axle_to_com * np.sin(x), phi_c, radius, samples)
    assert abs(a_star - a_ref) <= 1e-12
    assert abs(b_star - b_ref) <= 1e-12


def test_pitch_linearization_tends_to_continuous() -> None:
    """With many samples, κ tends to the continuous factor 3(sin r − r cos r)/r³."""
    kappa = continuous_shrink_factor(0.2)
    errors = [abs(PitchLinearization(L, samples=n).kappa - kappa) for n in (11, 101, 1001, 10001)]
    assert all(later < 0.11 * earlier for earlier, later in itertools.pairwise(errors))
    assert PitchLinearization(L, samples=10001).gains(0.3)[1] == pytest.approx(
        continuous_sin_slope(0.3, 0.2, L), abs=1e-6
    )


@pytest.mark.parametrize("phi_c", [-0.4, 0.0, 0.1, 2.0])
def test_pitch_jacobian_method(phi_c: float) -> None:
    """method="jacobian" gives exactly (−L sin φ_c, L cos φ_c), whatever the radius."""
    pitch = PitchLinearization(L, method="jacobian", radius=0.9, samples=3)
    assert pitch.kappa == 1.0
    assert pitch.gains(phi_c) == (-L * math.sin(phi_c), L * math.cos(phi_c))


def test_pitch_attributes_and_defaults() -> None:
    """The defaults are OLQP over ±0.2 rad with 41 samples; attributes and repr show them."""
    pitch = PitchLinearization(0.5)
    assert (pitch.axle_to_com, pitch.method, pitch.radius, pitch.samples) == (0.5, "olqp", 0.2, 41)
    assert LINEARIZATION_METHODS == ("olqp", "jacobian")
    assert repr(pitch) == (
        "PitchLinearization(axle_to_com=0.5, method='olqp', radius=0.2, samples=41)"
    )
    a_star, b_star = pitch.gains(0.1)
    assert isinstance(a_star, float)
    assert isinstance(b_star, float)
    with pytest.raises(AttributeError):
        pitch.radius = 0.3  # type: ignore[misc]


def test_docstring_error_figures() -> None:
    """The module docstring's max-error figures over ±0.2 rad are what they claim."""
    radius, samples = 0.2, 41
    pitch_olqp = PitchLinearization(L, radius=radius, samples=samples)
    pitch_jac = PitchLinearization(L, method="jacobian")

    def max_error(f, phi_c: float, slope: float) -> float:
        phi = np.linspace(phi_c - radius, phi_c + radius, 200_001)
        return float(np.max(np.abs(f(phi_c) + slope * (phi - phi_c) - f(phi))))

    def l_sin(x):
        return L * np.sin(x)

    def l_cos(x):
        return L * np.cos(x)

    figures = {
        "b_olqp": pitch_olqp.gains(0.1)[1],
        "b_jac": pitch_jac.gains(0.1)[1],
        "sin_olqp_0.1": 1e3 * max_error(l_sin, 0.1, pitch_olqp.gains(0.1)[1]),
        "sin_jac_0.1": 1e3 * max_error(l_sin, 0.1, pitch_jac.gains(0.1)[1]),
        "sin_olqp_0": 1e3 * max_error(l_sin, 0.0, pitch_olqp.gains(0.0)[1]),
        "sin_jac_0": 1e3 * max_error(l_sin, 0.0, pitch_jac.gains(0.0)[1]),
        "cos_olqp_0.1": 1e3 * max_error(l_cos, 0.1, pitch_olqp.gains(0.1)[0]),
        "cos_jac_0.1": 1e3 * max_error(l_cos, 0.1, pitch_jac.gains(0.1)[0]),
    }
    doc = linearization.__doc__ or ""
    assert f"= {figures['b_olqp']:.5f} m/rad: max error {figures['sin_olqp_0.1']:.3f} mm" in doc
    assert f"= {figures['b_jac']:.5f} m/rad: max error {figures['sin_jac_0.1']:.3f} mm" in doc
    assert f"{figures['sin_olqp_0']:.3f} mm against {figures['sin_jac_0']:.3f} mm" in doc
    assert (
        f"({figures['cos_olqp_0.1']:.2f} mm with OLQP and "
        f"{figures['cos_jac_0.1']:.2f} mm with the Jacobian" in doc
    )
    assert figures["sin_olqp_0.1"] < figures["sin_jac_0.1"]
    assert figures["sin_olqp_0"] < figures["sin_jac_0"]


# --- error paths ------------------------------------------------------------------------
def test_parameter_error_is_a_value_error_with_data() -> None:
    """Errors are ParameterError (a TwipError and ValueError) and carry field and value."""
    with pytest.raises(ParameterError) as info:
        optimal_linearization(np.sin, 0.0, -0.1)
    assert isinstance(info.value, TwipError)
    assert isinstance(info.value, ValueError)
    assert (info.value.field, info.value.value) == ("radius", -0.1)


@pytest.mark.parametrize("radius", [0.0, -0.2, math.nan, math.inf, -math.inf, "0.2", True, None])
def test_bad_radius(radius) -> None:
    """A radius that is not a finite number > 0 is refused everywhere it is taken."""
    match = r"radius = .* is invalid: expected a finite real number > 0"
    with pytest.raises(ParameterError, match=match):
        optimal_linearization(np.sin, 0.0, radius)
    with pytest.raises(ParameterError, match=match):
        sample_offsets(radius)
    with pytest.raises(ParameterError, match=match):
        PitchLinearization(L, radius=radius)
    with pytest.raises(ParameterError, match=match):
        continuous_shrink_factor(radius)
    with pytest.raises(ParameterError, match=match):
        continuous_sin_slope(0.0, radius)
    with pytest.raises(ParameterError, match=match):
        continuous_cos_slope(0.0, radius)


@pytest.mark.parametrize("samples", [1, 0, -5, 2.5, 41.0, True, "41", None])
def test_bad_samples(samples) -> None:
    """A number of samples that is not an integer >= 2 is refused."""
    match = r"samples = .* is invalid: expected an integer >= 2"
    with pytest.raises(ParameterError, match=match):
        optimal_linearization(np.sin, 0.0, 0.2, samples)
    with pytest.raises(ParameterError, match=match):
        sample_offsets(0.2, samples)
    with pytest.raises(ParameterError, match=match):
        PitchLinearization(L, samples=samples)


@pytest.mark.parametrize("x_c", [math.nan, math.inf, "0.1", None, True])
def test_bad_operating_point(x_c) -> None:
    """An operating point that is not a finite real number is refused."""
    match = r"x_c = .* is invalid: expected a finite real number"
    with pytest.raises(ParameterError, match=match):
        optimal_linearization(np.sin, x_c, 0.2)
    with pytest.raises(ParameterError, match=match):
        jacobian_linearization(np.sin, x_c)
    with pytest.raises(ParameterError, match=match):
        continuous_sin_slope(x_c, 0.2)
    with pytest.raises(ParameterError, match=match):
        continuous_cos_slope(x_c, 0.2)


@pytest.mark.parametrize("amplitude", [math.nan, math.inf, "1"])
def test_bad_amplitude(amplitude) -> None:
    """A closed form's amplitude must be a finite real number."""
    match = r"amplitude = .* is invalid: expected a finite real number"
    with pytest.raises(ParameterError, match=match):
        continuous_sin_slope(0.0, 0.2, amplitude)
    with pytest.raises(ParameterError, match=match):
        continuous_cos_slope(0.0, 0.2, amplitude)


@pytest.mark.parametrize(
    "f",
    [
        lambda x: np.where(x > 0.25, np.nan, np.sin(x)),
        lambda x: np.where(x < -0.05, -np.inf, x),
        lambda x: np.where(x == 0.1, np.nan, x),
    ],
    ids=["nan_at_edge", "inf_at_edge", "nan_at_x_c"],
)
def test_non_finite_function_values(f) -> None:
    """A function that is NaN or inf at x_c or at any sample point is refused."""
    match = r"expected finite values over the region of interest, got f\(.*\) = (nan|-?inf)"
    with pytest.raises(ParameterError, match=match):
        optimal_linearization(f, 0.1, 0.2)
    with pytest.raises(ParameterError, match=match):
        jacobian_linearization(f, 0.1, step=0.2)


def test_function_not_vectorized() -> None:
    """A function that does not map shape (m,) to shape (m,) real values is refused."""
    with pytest.raises(ParameterError, match=r"expected a vectorized callable.*got \(\)"):
        optimal_linearization(lambda x: 3.0, 0.0, 0.2)
    with pytest.raises(ParameterError, match=r"expected a vectorized callable.*got \(3, 1\)"):
        jacobian_linearization(lambda x: x[:, np.newaxis], 0.0)
    with pytest.raises(ParameterError, match=r"returning real numbers, got dtype complex128"):
        optimal_linearization(lambda x: np.exp(1j * x), 0.0, 0.2)


@pytest.mark.parametrize(
    ("weights", "match"),
    [
        (lambda x: -np.ones_like(x), r"finite weights >= 0"),
        (lambda x: np.full_like(x, np.nan), r"finite weights >= 0"),
        (
            lambda x: np.ones(3),
            r"real numbers of shape \(41,\), got dtype float64 and shape \(3,\)",
        ),
        (lambda x: 1.0, r"real numbers of shape \(41,\), got dtype float64 and shape \(\)"),
        (lambda x: np.zeros_like(x), r"a positive weight at some sample point other than x_c"),
        (lambda x: (np.abs(x - 0.1) < 1e-12).astype(float), r"KKT matrix is singular"),
    ],
    ids=["negative", "nan", "wrong_shape", "scalar", "all_zero", "only_at_x_c"],
)
def test_bad_weights(weights, match: str) -> None:
    """Weights must be finite, >= 0, of the grid's shape and positive away from x_c."""
    with pytest.raises(ParameterError, match=r"weights = .* is invalid: expected .*" + match):
        optimal_linearization(np.sin, 0.1, 0.2, weights=weights)


@pytest.mark.parametrize("step", [0.0, -1e-6, math.nan, math.inf, "1e-6"])
def test_bad_step(step) -> None:
    """A difference step that is not a finite number > 0 is refused."""
    with pytest.raises(ParameterError, match=r"step = .* is invalid: expected a finite real"):
        jacobian_linearization(np.sin, 0.0, step)


@pytest.mark.parametrize("axle_to_com", [0.0, -0.5, math.nan, math.inf, "0.5", None])
def test_bad_axle_to_com(axle_to_com) -> None:
    """PitchLinearization refuses an L that is not a finite length > 0."""
    with pytest.raises(ParameterError, match=r"axle_to_com = .* expected a finite real .*\[m\]"):
        PitchLinearization(axle_to_com)


@pytest.mark.parametrize("method", ["newton", "OLQP", "", None, 1])
def test_bad_method(method) -> None:
    """An unknown method is refused with the list of valid choices."""
    with pytest.raises(ParameterError, match=r"method = .* expected one of 'olqp', 'jacobian'"):
        PitchLinearization(L, method=method)


@pytest.mark.parametrize("phi_c", [math.nan, math.inf, -math.inf])
def test_bad_pitch(phi_c: float) -> None:
    """The gains method refuses a non-finite pitch rather than return NaN slopes."""
    with pytest.raises(ParameterError, match=r"phi_c = .* expected a finite pitch angle"):
        PitchLinearization(L).gains(phi_c)
