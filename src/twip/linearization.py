r"""Optimal linearization via quadratic programming (OLQP).

The MPC's kinematics constraints (22g)–(22j) replace the nonlinear relations
$z_b = L\cos\phi$ (4b) and $s_b = \frac{R}{2}(\theta_r + \theta_l) + L\sin\phi$
(4c) by affine ones around the current pitch $\phi_c$. The paper takes the slopes
$a^*, b^*$ from OLQP (Shen & Hong, RA-L 2020, ref. [16]) instead of the Jacobian.

**The problem.** Given a scalar function $f$, an operating point $x_c$ and a
region of interest $[x_c - r, x_c + r]$ sampled on a uniform grid
$x_i = x_c + \delta_i$, $\delta_i \in [-r, r]$, $i = 1, \dots, n$, OLQP
fits the affine model $c_0 + a\,(x - x_c)$ that is exact at $x_c$ and has the
least (optionally weighted) squared error over the region:

$$
\min_{c_0,\,a}\; \sum_{i=1}^{n} w_i \bigl(c_0 + a\,\delta_i - f(x_i)\bigr)^2
\quad \text{s.t.} \quad c_0 = f(x_c).
$$

With $z = (c_0, a)$, $\Phi = [\mathbf{1}\;\; \delta]$ (one row
$[1, \delta_i]$ per sample), $W = \operatorname{diag}(w)$ and
$y_i = f(x_i)$, this is the equality-constrained QP
$\min \tfrac12 z^\top H z + g^\top z$ s.t. $e^\top z = f(x_c)$ with
$H = 2\Phi^\top W \Phi$, $g = -2\Phi^\top W y$, $e = (1, 0)$. Its
optimum is the solution of the KKT system

$$
\begin{bmatrix} H & e \\ e^\top & 0 \end{bmatrix}
\begin{bmatrix} z \\ \lambda \end{bmatrix}
=
\begin{bmatrix} -g \\ f(x_c) \end{bmatrix},
$$

which is 3 × 3 and solved directly with numpy (no QP solver). It is nonsingular exactly
when $\sum_i w_i \delta_i^2 > 0$.
[`optimal_linearization`][twip.linearization.optimal_linearization] solves it in the
scaled variable $a r$ (basis $\delta_i / r \in [-1, 1]$) so that its
conditioning does not degrade as the radius shrinks. Eliminating $c_0$ gives the
closed form

$$
a^* = \frac{\sum_i w_i \bigl(f(x_c + \delta_i) - f(x_c)\bigr)\,\delta_i}
           {\sum_i w_i \delta_i^2}.
$$

**The pitch kinematics.** For $f = L\sin$ and $f = L\cos$ on a symmetric grid
the angle-sum identities turn the closed form into a constant times the Jacobian,

$$
b^* = L\cos\phi_c\,\kappa, \qquad a^* = -L\sin\phi_c\,\kappa, \qquad
\kappa = \frac{\sum_i \sin(\delta_i)\,\delta_i}{\sum_i \delta_i^2},
$$

(the terms in $\sum_i (\cos\delta_i - 1)\,\delta_i$ vanish because the grid is
symmetric), so [`PitchLinearization`][twip.linearization.PitchLinearization] precomputes $\kappa$
once and each
control tick costs one ``sin``, one ``cos`` and two products. In the continuous limit
(the integral of the squared error over the interval),
$\kappa \to 3(\sin r - r\cos r)/r^3 = 1 - r^2/10 + O(r^4)$
([`continuous_shrink_factor`][twip.linearization.continuous_shrink_factor]), and $\kappa \to 1$ (the
Jacobian) as
$r \to 0$.

**Why it beats the Jacobian over a region.** The Jacobian slope is optimal only
infinitesimally close to $x_c$; the OLQP slope minimizes the squared error over the
whole region of interest, where the MPC's predicted pitch actually lives over the
horizon. For $f = L\sin\phi$ with $L = 0.5$ m (Table I) at
$\phi_c = 0.1$ rad and the default region ±0.2 rad (41 samples), the largest
error over the region (evaluated on a fine grid by
``tests/test_linearization.py::test_docstring_error_figures``) is

* OLQP, $b^*$ = 0.49542 m/rad: max error 1.240 mm;
* Jacobian, $L\cos\phi_c$ = 0.49750 m/rad: max error 1.657 mm;

and at $\phi_c = 0$ it is 0.246 mm against 0.665 mm. The part of the error that
comes from curvature at $x_c$ (here $L\sin\phi_c(\cos\delta - 1)$) cannot be
removed by any slope because the model is pinned to $f(x_c)$, which is why the
advantage of OLQP shrinks away from $\phi_c = 0$; for $L\cos$ that term dominates
the error (9.94 mm with OLQP and 9.98 mm with the Jacobian at ±0.2 rad).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from numbers import Integral, Real
from typing import Final

import numpy as np
from numpy.typing import NDArray

from twip.exceptions import ParameterError

__all__ = [
    "LINEARIZATION_METHODS",
    "PitchLinearization",
    "continuous_cos_slope",
    "continuous_shrink_factor",
    "continuous_sin_slope",
    "jacobian_linearization",
    "optimal_linearization",
    "sample_offsets",
]

#: Methods accepted by [`PitchLinearization`][twip.linearization.PitchLinearization].
LINEARIZATION_METHODS: Final[tuple[str, ...]] = ("olqp", "jacobian")

#: Default half-width of the region of interest around φ_c, in [rad].
DEFAULT_PITCH_RADIUS: Final[float] = 0.2

#: Default number of samples of the region of interest.
DEFAULT_SAMPLES: Final[int] = 41

#: Below this radius in [rad],
#: [`continuous_shrink_factor`][twip.linearization.continuous_shrink_factor] uses its Taylor series,
#: which avoids the cancellation in sin r − r cos r ≈ r³/3.
_SERIES_RADIUS: Final[float] = 1.0

#: Taylor coefficients of 3(sin r − r cos r)/r³ in powers of r²:
#: 3·(−1)^(k+1)·2k/(2k+1)! for k = 1, ..., 8 (the first omitted term is 4.4e-16·r¹⁶).
_SERIES_COEFFS: Final[tuple[float, ...]] = tuple(
    3.0 * (-1.0) ** (k + 1) * 2.0 * k / math.factorial(2 * k + 1) for k in range(1, 9)
)

ScalarFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]
WeightFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]


# --- validation ---------------------------------------------------------------------
def _check_finite_real(field: str, value: object) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(field, value, "a finite real number")
    number = float(value)
    if not math.isfinite(number):
        raise ParameterError(field, value, "a finite real number")
    return number


def _check_positive(field: str, value: object, unit: str) -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ParameterError(field, value, f"a finite real number > 0 in [{unit}]")
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise ParameterError(field, value, f"a finite real number > 0 in [{unit}]")
    return number


def _check_samples(samples: object) -> int:
    """Return ``samples`` as an int, or raise if it is not an integer >= 2."""
    if isinstance(samples, bool) or not isinstance(samples, Integral) or samples < 2:
        raise ParameterError(
            "samples", samples, "an integer >= 2 (two points are needed to fit a slope)"
        )
    return int(samples)


def _evaluate(f: ScalarFunction, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Evaluate the vectorized ``f`` at ``points``, checking shape and finiteness."""
    raw = np.asarray(f(points))
    if raw.dtype.kind not in "biuf":
        raise ParameterError("f", f, f"a callable returning real numbers, got dtype {raw.dtype}")
    if raw.shape != points.shape:
        raise ParameterError(
            "f",
            f,
            f"a vectorized callable: an input of shape {points.shape} must give an output "
            f"of the same shape, got {raw.shape} (use numpy functions, or np.vectorize)",
        )
    values = raw.astype(np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        index = int(np.argmax(bad))
        raise ParameterError(
            "f",
            f,
            f"finite values over the region of interest, got f({float(points[index])!r}) = "
            f"{float(values[index])!r} (move x_c or shrink the radius)",
        )
    return values


def _evaluate_weights(
    weights: WeightFunction, points: NDArray[np.float64], offsets: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Evaluate ``weights`` at ``points`` and check they define a solvable problem."""
    raw = np.asarray(weights(points))
    if raw.dtype.kind not in "biuf" or raw.shape != points.shape:
        raise ParameterError(
            "weights",
            weights,
            f"a vectorized callable returning real numbers of shape {points.shape}, "
            f"got dtype {raw.dtype} and shape {raw.shape}",
        )
    values = raw.astype(np.float64)
    if not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ParameterError("weights", weights, "finite weights >= 0 at every sample point")
    if not np.dot(values, offsets * offsets) > 0.0:
        raise ParameterError(
            "weights",
            weights,
            "a positive weight at some sample point other than x_c (otherwise the slope "
            "is not determined and the KKT matrix is singular)",
        )
    return values


# --- OLQP ---------------------------------------------------------------------------
def sample_offsets(radius: float, samples: int = DEFAULT_SAMPLES) -> NDArray[np.float64]:
    r"""Return the uniform sampling grid $\delta_i$ of the region of interest.

    The grid spans $[-r, r]$ with both endpoints, and is exactly antisymmetric in
    floating point ($\delta_{n+1-i} = -\delta_i$; the middle point is 0 when
    ``samples`` is odd), so odd sums over it vanish to rounding.

    Args:
        radius: Half-width $r$ of the region in the units of x; > 0.
        samples: Number $n$ of grid points; >= 2.

    Returns:
        Offsets $\delta_i$ from the operating point, shape (samples,).

    Raises:
        ParameterError: If ``radius`` is not finite and > 0, or ``samples`` < 2.
    """
    r = _check_positive("radius", radius, "units of x")
    n = _check_samples(samples)
    grid = r * np.linspace(-1.0, 1.0, n)
    return 0.5 * (grid - grid[::-1])


def optimal_linearization(
    f: ScalarFunction,
    x_c: float,
    radius: float,
    samples: int = DEFAULT_SAMPLES,
    *,
    weights: WeightFunction | None = None,
) -> tuple[float, float]:
    r"""Linearize ``f`` at ``x_c`` optimally over ``[x_c - radius, x_c + radius]`` (OLQP).

    Solves the equality-constrained least-squares QP of the module docstring through
    its KKT system:

    $$
    \min_{c_0,\,a} \sum_{i=1}^{n} w_i \bigl(c_0 + a\,\delta_i - f(x_c + \delta_i)\bigr)^2
    \quad \text{s.t.} \quad c_0 = f(x_c),
    $$

    so that $f(x) \approx f(x_c) + a^*(x - x_c)$ near $x_c$.

    Args:
        f: Scalar function, vectorized: maps an array of shape (m,) of points to an
            array of shape (m,) of values (e.g. ``np.sin`` or ``lambda x: 0.5 * np.cos(x)``).
        x_c: Operating point, in the units of x.
        radius: Half-width $r$ of the region of interest, in the units of x; > 0.
        samples: Number $n$ of uniformly spaced sample points, endpoints included;
            >= 2 (need not be odd).
        weights: Optional vectorized callable giving the weight $w_i \ge 0$ of each
            sample point from the points $x_i$ (shape (n,) to shape (n,)), for a
            weighted region of interest. None (default) weights every point by 1.

    Returns:
        ``(value, slope)``: $f(x_c)$ (which the equality constraint enforces
        exactly) in the units of f, and the optimal slope $a^*$ in units of f per
        unit of x.

    Raises:
        ParameterError: If ``x_c`` is not finite, ``radius`` is not finite and > 0,
            ``samples`` is not an integer >= 2, ``f`` is not vectorized or gives a
            non-finite value at ``x_c`` or at a sample point, or ``weights`` are not
            finite and >= 0 with a positive weight away from ``x_c``.
    """
    center = _check_finite_real("x_c", x_c)
    r = _check_positive("radius", radius, "units of x")
    offsets = sample_offsets(r, samples)
    points = center + offsets
    values = _evaluate(f, np.concatenate(([center], points)))
    value_c, y = float(values[0]), values[1:]
    if weights is None:
        w = np.ones_like(offsets)
    else:
        w = _evaluate_weights(weights, points, offsets)

    # Scaled basis u_i = δ_i / r in [-1, 1]; the decision variables are (c0, a·r).
    phi = np.column_stack((np.ones_like(offsets), offsets / r))
    weighted_phi = phi * w[:, np.newaxis]
    hessian = 2.0 * (phi.T @ weighted_phi)
    gradient = -2.0 * (weighted_phi.T @ y)
    kkt = np.zeros((3, 3))
    kkt[:2, :2] = hessian
    kkt[0, 2] = kkt[2, 0] = 1.0  # equality constraint e = (1, 0): c0 = f(x_c)
    rhs = np.array([-gradient[0], -gradient[1], value_c])
    solution = np.linalg.solve(kkt, rhs)
    return value_c, float(solution[1] / r)


def jacobian_linearization(
    f: ScalarFunction, x_c: float, step: float = 1e-6
) -> tuple[float, float]:
    r"""Linearize ``f`` at ``x_c`` by its derivative, estimated by a central difference.

    $$
    f'(x_c) \approx \frac{f(x_c + h) - f(x_c - h)}{2h},
    $$

    with truncation error $h^2 f'''/6$ and rounding error about
    $\epsilon |f| / h$.

    Args:
        f: Scalar function, vectorized as in
            [`optimal_linearization`][twip.linearization.optimal_linearization].
        x_c: Operating point, in the units of x.
        step: Difference step $h$, in the units of x; > 0.

    Returns:
        ``(value, slope)``: $f(x_c)$ in the units of f and the estimated
        $f'(x_c)$ in units of f per unit of x.

    Raises:
        ParameterError: If ``x_c`` is not finite, ``step`` is not finite and > 0, or ``f``
            is not vectorized or gives a non-finite value.
    """
    center = _check_finite_real("x_c", x_c)
    h = _check_positive("step", step, "units of x")
    values = _evaluate(f, np.array([center - h, center, center + h]))
    return float(values[1]), float((values[2] - values[0]) / (2.0 * h))


# --- continuous closed forms --------------------------------------------------------
def continuous_shrink_factor(radius: float) -> float:
    r"""Return the ratio of the continuous OLQP slope of sin or cos to the Jacobian's.

    Minimizing $\int_{x_c-r}^{x_c+r} (f(x_c) + a(x - x_c) - f(x))^2\,dx$ gives
    $a^* = \int (f(x) - f(x_c))(x - x_c)\,dx \big/ \int (x - x_c)^2\,dx$. For
    $f = \sin$, $\sin(x_c + \delta) - \sin x_c = \sin x_c(\cos\delta - 1) +
    \cos x_c \sin\delta$; the first term is even in δ and integrates to zero against δ,
    and $\int_{-r}^{r} \delta\sin\delta\,d\delta = 2(\sin r - r\cos r)$,
    $\int_{-r}^{r} \delta^2\,d\delta = 2r^3/3$, so

    $$
    \frac{a^*}{f'(x_c)} = \frac{3(\sin r - r\cos r)}{r^3}
    = 1 - \frac{r^2}{10} + \frac{r^4}{280} - \cdots,
    $$

    and the same holds for cos. Below 1 rad the Taylor series (to $r^{14}$) is
    used, which avoids the cancellation in $\sin r - r\cos r$.

    Args:
        radius: Half-width $r$ of the interval in [rad]; > 0.

    Returns:
        The factor, dimensionless: 1 − r²/10 + O(r⁴), tending to 1 as r → 0.

    Raises:
        ParameterError: If ``radius`` is not finite and > 0.
    """
    r = _check_positive("radius", radius, "rad")
    if r < _SERIES_RADIUS:
        r2 = r * r
        total = 0.0
        for coeff in reversed(_SERIES_COEFFS):
            total = total * r2 + coeff
        return total
    return 3.0 * (math.sin(r) - r * math.cos(r)) / r**3


def continuous_sin_slope(x_c: float, radius: float, amplitude: float = 1.0) -> float:
    r"""Return the continuous OLQP slope of $L\sin$ at ``x_c``.

    $$
    a^* = L\cos(x_c)\,\frac{3(\sin r - r\cos r)}{r^3}.
    $$

    Args:
        x_c: Operating point in [rad].
        radius: Half-width $r$ of the interval in [rad]; > 0.
        amplitude: The factor $L$ (e.g. ``axle_to_com`` in [m]).

    Returns:
        The slope, in units of ``amplitude`` per [rad].

    Raises:
        ParameterError: If an argument is not finite, or ``radius`` <= 0.
    """
    center = _check_finite_real("x_c", x_c)
    scale = _check_finite_real("amplitude", amplitude)
    return scale * math.cos(center) * continuous_shrink_factor(radius)


def continuous_cos_slope(x_c: float, radius: float, amplitude: float = 1.0) -> float:
    r"""Return the continuous OLQP slope of $L\cos$ at ``x_c``.

    $$
    a^* = -L\sin(x_c)\,\frac{3(\sin r - r\cos r)}{r^3}.
    $$

    Args:
        x_c: Operating point in [rad].
        radius: Half-width $r$ of the interval in [rad]; > 0.
        amplitude: The factor $L$ (e.g. ``axle_to_com`` in [m]).

    Returns:
        The slope, in units of ``amplitude`` per [rad].

    Raises:
        ParameterError: If an argument is not finite, or ``radius`` <= 0.
    """
    center = _check_finite_real("x_c", x_c)
    scale = _check_finite_real("amplitude", amplitude)
    return -scale * math.sin(center) * continuous_shrink_factor(radius)


# --- pitch kinematics for the MPC ---------------------------------------------------
class PitchLinearization:
    r"""Slopes of the linearized pitch kinematics (22g)–(22j), cheap enough for each tick.

    Linearizes $z_b = L\cos\phi$ (4b) and the pitch part $L\sin\phi$ of
    $s_b$ (4c) around $\phi_c$:

    $$
    \begin{aligned}
    z_b &\approx L\cos\phi_c + a^*(\phi - \phi_c), \qquad a^* = -L\sin\phi_c\,\kappa,
    \quad \text{(22g)} \\
    s_b &\approx \tfrac{R}{2}(\theta_r + \theta_l) + L\sin\phi_c + b^*(\phi - \phi_c),
    \qquad b^* = L\cos\phi_c\,\kappa, \quad \text{(22i)}
    \end{aligned}
    $$

    where $\kappa = \sum_i \sin(\delta_i)\delta_i / \sum_i \delta_i^2$ over the
    fixed grid of [`sample_offsets`][twip.linearization.sample_offsets] for ``method="olqp"`` (the
    exact solution of the
    sampled OLQP problem of [`optimal_linearization`][twip.linearization.optimal_linearization],
    precomputed once here), and
    $\kappa = 1$ for ``method="jacobian"``. The velocity constraints (22h), (22j)
    use the same slopes.

    Args:
        axle_to_com: Distance $L$ from the wheel axle to the body CoM in [m]; > 0.
        method: ``"olqp"`` (the paper's choice) or ``"jacobian"``.
        radius: Half-width of the region of interest around $\phi_c$ in [rad]; > 0.
            Only used by ``"olqp"``.
        samples: Number of samples of the region of interest; >= 2. Only used by
            ``"olqp"``.

    Raises:
        ParameterError: If ``axle_to_com`` or ``radius`` is not finite and > 0,
            ``samples`` is not an integer >= 2, or ``method`` is unknown.
    """

    __slots__ = ("_axle_to_com", "_kappa", "_method", "_radius", "_samples")

    def __init__(
        self,
        axle_to_com: float,
        method: str = "olqp",
        radius: float = DEFAULT_PITCH_RADIUS,
        samples: int = DEFAULT_SAMPLES,
    ) -> None:
        self._axle_to_com = _check_positive("axle_to_com", axle_to_com, "m")
        if not isinstance(method, str) or method not in LINEARIZATION_METHODS:
            raise ParameterError(
                "method", method, "one of " + ", ".join(repr(m) for m in LINEARIZATION_METHODS)
            )
        self._method = method
        self._radius = _check_positive("radius", radius, "rad")
        self._samples = _check_samples(samples)
        if method == "olqp":
            offsets = sample_offsets(self._radius, self._samples)
            self._kappa = float(np.dot(np.sin(offsets), offsets) / np.dot(offsets, offsets))
        else:
            self._kappa = 1.0

    @property
    def axle_to_com(self) -> float:
        """Distance L from the wheel axle to the body CoM in [m]."""
        return self._axle_to_com

    @property
    def method(self) -> str:
        """Linearization method, ``"olqp"`` or ``"jacobian"``."""
        return self._method

    @property
    def radius(self) -> float:
        """Half-width of the region of interest around φ_c in [rad]."""
        return self._radius

    @property
    def samples(self) -> int:
        """Number of samples of the region of interest."""
        return self._samples

    @property
    def kappa(self) -> float:
        """Ratio κ of the slopes to the Jacobian's, dimensionless (1 for the Jacobian)."""
        return self._kappa

    def gains(self, phi_c: float) -> tuple[float, float]:
        r"""Return the slopes $(a^*, b^*)$ of (22g) and (22i) at the pitch ``phi_c``.

        $$
        a^* = -L\sin(\phi_c)\,\kappa, \qquad b^* = L\cos(\phi_c)\,\kappa.
        $$

        Args:
            phi_c: Operating pitch angle $\phi_c$ in [rad].

        Returns:
            ``(a_star, b_star)``: slope of $z_b$ and of the pitch part of
            $s_b$ with respect to $\phi$, both in [m/rad].

        Raises:
            ParameterError: If ``phi_c`` is not finite.
        """
        if not math.isfinite(phi_c):
            raise ParameterError("phi_c", phi_c, "a finite pitch angle in [rad]")
        scale = self._axle_to_com * self._kappa
        return -scale * math.sin(phi_c), scale * math.cos(phi_c)

    def __repr__(self) -> str:
        return (
            f"PitchLinearization(axle_to_com={self._axle_to_com!r}, method={self._method!r}, "
            f"radius={self._radius!r}, samples={self._samples!r})"
        )
