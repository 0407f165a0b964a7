"""Orthogonal collocation on finite elements: the polynomial machinery of the transcription.

On each interval [t_k, t_k + h] a state is the Lagrange polynomial through its value at the
interval start (τ = 0) and at ``degree`` collocation points τ_1..τ_d (Gauss-Legendre or
Gauss-Radau roots, from CasADi).  ``C`` gives the derivative at the collocation points, ``D`` the
value at τ = 1 (continuity) and ``B`` the quadrature weights.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class Collocation:
    degree: int = 3
    scheme: str = "legendre"

    @cached_property
    def tau(self) -> np.ndarray:
        """[0, τ_1, ..., τ_d]."""
        return np.concatenate([[0.0], ca.collocation_points(self.degree, self.scheme)])

    @cached_property
    def _basis(self) -> list[np.poly1d]:
        tau = self.tau
        polys = []
        for j in range(len(tau)):
            p = np.poly1d([1.0])
            for r in range(len(tau)):
                if r != j:
                    p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
            polys.append(p)
        return polys

    @cached_property
    def C(self) -> np.ndarray:
        """C[j, r] = dℓ_j/dτ at τ_r: ẋ(τ_r) h = Σ_j C[j, r] x_j."""
        return np.array([[np.polyder(p)(r) for r in self.tau] for p in self._basis])

    @cached_property
    def D(self) -> np.ndarray:
        """ℓ_j(1): x(t_k + h) = Σ_j D[j] x_j."""
        return np.array([p(1.0) for p in self._basis])

    @cached_property
    def B(self) -> np.ndarray:
        """∫_0^1 ℓ_j dτ: quadrature weights."""
        return np.array([np.polyint(p)(1.0) for p in self._basis])

    def basis(self, tau, derivative: int = 0) -> np.ndarray:
        """Values (or derivatives) of the Lagrange basis at ``tau``: shape (len(tau), d+1)."""
        tau = np.atleast_1d(np.asarray(tau, float))
        return np.column_stack([np.polyder(p, derivative)(tau) if derivative else p(tau)
                                for p in self._basis])
