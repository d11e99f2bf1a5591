"""Linear dynamics ``x' = A x + B u``: time-invariant (LTI) and time-varying (LTV)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from nerfreach.errors import NerfreachError
from nerfreach.geometry.validation import as_finite_array, as_time


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class LinearSystem:
    """A linear time-invariant system ``x' = A x + B u``.

    Attributes:
        A: (n, n) state matrix.
        B: (n, m) input matrix.
    """

    A: np.ndarray
    B: np.ndarray
    _nilpotent: bool = field(init=False, repr=False)
    _double_integrator_dim: int | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = as_finite_array(self.A, "A", ndim=2)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise NerfreachError(f"A: expected a square (n, n) matrix, got shape {A.shape}")
        B = as_finite_array(self.B, "B", ndim=2)
        if B.shape[0] != A.shape[0] or B.shape[1] == 0:
            raise NerfreachError(
                f"B: expected shape ({A.shape[0]}, m) to match A {A.shape}, got {B.shape}"
            )
        object.__setattr__(self, "A", _frozen(A))
        object.__setattr__(self, "B", _frozen(B))
        object.__setattr__(self, "_nilpotent", bool(np.all(A @ A == 0.0)))
        object.__setattr__(self, "_double_integrator_dim", _double_integrator_dim(A, B))

    @classmethod
    def double_integrator(cls, dim: int = 3) -> LinearSystem:
        """The ``dim``-axis double integrator ``p'' = u``.

        The state is ordered ``[p; v]`` (all positions, then all velocities), so
        ``A = [[0, I], [0, 0]]`` and ``B = [[0], [I]]``; the input is the acceleration.
        The paper orders the same state ``[x, x', y, y', z, z']``; the sets are the same up to
        that permutation of coordinates.
        """
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            raise NerfreachError(f"dim: expected an integer >= 1, got {dim!r}")
        identity = np.eye(dim)
        zero = np.zeros((dim, dim))
        return cls(A=np.block([[zero, identity], [zero, zero]]), B=np.vstack([zero, identity]))

    @property
    def state_dim(self) -> int:
        """The number of states n."""
        return self.A.shape[0]

    @property
    def input_dim(self) -> int:
        """The number of inputs m."""
        return self.B.shape[1]

    @property
    def n(self) -> int:
        """Alias of :attr:`state_dim`."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Alias of :attr:`input_dim`."""
        return self.B.shape[1]

    @property
    def is_nilpotent(self) -> bool:
        """Whether ``A @ A == 0`` exactly (then ``Phi(t) = I + A t``: closed forms apply)."""
        return self._nilpotent

    @property
    def double_integrator_dim(self) -> int | None:
        """The number of axes when this is exactly :meth:`double_integrator`, else ``None``."""
        return self._double_integrator_dim

    def transition(self, t: float) -> np.ndarray:
        """Returns the state transition matrix ``Phi(t) = expm(A t)`` (exactly ``I + A t``
        when ``A^2 = 0``)."""
        time = float(t)
        if not np.isfinite(time):
            raise NerfreachError(f"t: expected a finite time, got {t}")
        if self._nilpotent:
            return np.eye(self.state_dim) + self.A * time
        return scipy.linalg.expm(self.A * time)

    def discretize(self, time_step: float) -> tuple[np.ndarray, np.ndarray]:
        """Returns the exact zero-order-hold pair ``(Phi(h), Gamma(h))`` for step ``h``.

        ``x_{k+1} = Phi(h) x_k + Gamma(h) u_k`` with ``Gamma(h) = int_0^h Phi(r) dr B``.
        """
        step = as_time(time_step, "time_step")
        n, m = self.state_dim, self.input_dim
        if self._nilpotent:
            return (
                np.eye(n) + self.A * step,
                (np.eye(n) * step + self.A * (step * step / 2.0)) @ self.B,
            )
        augmented = np.zeros((n + m, n + m))
        augmented[:n, :n] = self.A
        augmented[:n, n:] = self.B
        exponential = scipy.linalg.expm(augmented * step)
        return exponential[:n, :n], exponential[:n, n:]


def _double_integrator_dim(A: np.ndarray, B: np.ndarray) -> int | None:
    n = A.shape[0]
    if n % 2 or B.shape[1] != n // 2:
        return None
    dim = n // 2
    identity = np.eye(dim)
    zero = np.zeros((dim, dim))
    expected_A = np.block([[zero, identity], [zero, zero]])
    expected_B = np.vstack([zero, identity])
    if np.array_equal(A, expected_A) and np.array_equal(B, expected_B):
        return dim
    return None


@dataclass(frozen=True, eq=False)
class TimeVaryingSystem:
    """A linear time-varying system ``x'(t) = A(t) x(t) + B(t) u(t)`` (the paper's Eq. 1).

    Attributes:
        A: callable ``t -> (n, n)`` array.
        B: callable ``t -> (n, m)`` array.
    The dimensions are read from ``A(0)`` and ``B(0)`` when the system is made.
    """

    A: Callable[[float], np.ndarray]
    B: Callable[[float], np.ndarray]
    _state_dim: int = field(init=False, repr=False)
    _input_dim: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("A", "B"):
            if not callable(getattr(self, name)):
                raise NerfreachError(f"{name}: expected a callable t -> matrix, got a value")
        A0 = as_finite_array(self.A(0.0), "A(0)", ndim=2)
        if A0.shape[0] != A0.shape[1] or A0.shape[0] == 0:
            raise NerfreachError(f"A(0): expected a square (n, n) matrix, got shape {A0.shape}")
        B0 = as_finite_array(self.B(0.0), "B(0)", ndim=2)
        if B0.shape[0] != A0.shape[0] or B0.shape[1] == 0:
            raise NerfreachError(
                f"B(0): expected shape ({A0.shape[0]}, m) to match A(0) {A0.shape}, got {B0.shape}"
            )
        object.__setattr__(self, "_state_dim", A0.shape[0])
        object.__setattr__(self, "_input_dim", B0.shape[1])

    @classmethod
    def from_lti(cls, system: LinearSystem) -> TimeVaryingSystem:
        """The constant system ``(A, B)`` seen as time-varying (for checks and mixing)."""
        A, B = system.A, system.B
        return cls(A=lambda t: A, B=lambda t: B)

    @property
    def state_dim(self) -> int:
        """The number of states n."""
        return self._state_dim

    @property
    def input_dim(self) -> int:
        """The number of inputs m."""
        return self._input_dim

    @property
    def n(self) -> int:
        """Alias of :attr:`state_dim`."""
        return self._state_dim

    @property
    def m(self) -> int:
        """Alias of :attr:`input_dim`."""
        return self._input_dim

    def matrices(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Returns ``(A(t), B(t))`` checked for shape and finiteness."""
        A = as_finite_array(self.A(t), f"A({t})", ndim=2)
        B = as_finite_array(self.B(t), f"B({t})", ndim=2)
        if A.shape != (self._state_dim, self._state_dim) or B.shape != (
            self._state_dim,
            self._input_dim,
        ):
            raise NerfreachError(
                f"A({t}), B({t}): expected shapes {(self._state_dim,) * 2} and "
                f"{(self._state_dim, self._input_dim)}, got {A.shape} and {B.shape}"
            )
        return A, B


System = LinearSystem | TimeVaryingSystem
