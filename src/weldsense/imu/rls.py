"""Recursive least squares (METHODS.md I6) and the thesis's switching predictor (I7).

RLS with forgetting factor λ (memory ≈ 1/(1−λ) samples) and regularisation σ,
started at W(0) = 0, P(0) = I/σ; per sample, with regressor U and desired d:

    K = P U / (λ + Uᴴ P U)
    ξ = d − Wᴴ U
    W ← W + K ξ*
    P ← (P − K Uᴴ P) / λ

:class:`RLS` is that filter over any regressor (scalar or vector d).
:class:`ARPredictor` uses it to predict a signal from its own past: U = the last p
samples, d = the new sample, so Wᴴ U is the one-step prediction, and
``predict(horizon)`` runs the model forward for latency compensation.
:class:`SwitchingPredictor` is I7: it keeps *predicting* with the previous model
while a current model keeps updating in the background; when the previous model's
prediction error |ξ_prev| exceeds ``threshold`` the current model replaces it.
Frozen coefficients do not follow the noise, so the output is quieter; after a
change of motion it takes a little longer to follow.

Channels of a vector signal are independent predictors.  ``filter_signal`` is the
batch path (numba loop over the same equations); the classes are the per-sample
reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import ConfigError


def _check(order, lam, sigma):
    if int(order) < 1:
        raise ConfigError(f"RLS: order must be >= 1, got {order!r}")
    if not 0.0 < lam <= 1.0:
        raise ConfigError(f"RLS: forgetting factor lam must be in (0, 1], got {lam!r}")
    if not sigma > 0.0:
        raise ConfigError(f"RLS: regularisation sigma must be > 0, got {sigma!r}")


class RLS:
    """Exponentially weighted RLS: d ≈ Wᴴ U, W (n,) for scalar d or (n, m) for d in C^m."""

    def __init__(
        self,
        n: int,
        lam: float = 0.99,
        sigma: float = 1e-2,
        outputs: int | None = None,
        dtype=float,
    ):
        _check(n, lam, sigma)
        self.n = int(n)
        self.lam = float(lam)
        self.sigma = float(sigma)
        shape = (self.n,) if outputs is None else (self.n, int(outputs))
        self.W = np.zeros(shape, dtype=dtype)  # W(0) = 0
        self.P = np.eye(self.n, dtype=dtype) / self.sigma  # P(0) = I / σ
        self.xi = np.zeros(shape[1:], dtype=dtype)

    def update(self, U, d):
        """One sample; returns the a-priori error ξ = d − Wᴴ U."""
        U = np.asarray(U).reshape(self.n)
        P = self.P
        PU = P @ U
        # K = P U / (λ + Uᴴ P U)
        K = PU / (self.lam + np.vdot(U, PU))
        # ξ = d − Wᴴ U
        xi = np.asarray(d) - self.W.conj().T @ U
        # W ← W + K ξ*
        self.W = self.W + np.multiply.outer(K, np.conj(xi))
        # P ← (P − K Uᴴ P) / λ
        self.P = (P - np.outer(K, U.conj() @ P)) / self.lam
        self.xi = xi
        return xi

    def predict(self, U):
        """Wᴴ U."""
        return self.W.conj().T @ np.asarray(U).reshape(self.n)

    def get_state(self):
        return {"W": self.W.copy(), "P": self.P.copy()}

    def set_state(self, st):
        self.W = np.array(st["W"], copy=True)
        self.P = np.array(st["P"], copy=True)


class ARPredictor:
    """Predict a scalar signal from its last ``order`` samples with RLS (plain RLS, I6).

    ``update(x)`` takes the new sample and returns the model's a-priori prediction of
    it (the filter output); ``predict(h)`` returns the prediction h samples ahead of
    the last sample.
    """

    switching = False

    def __init__(self, order: int = 4, lam: float = 0.99, sigma: float = 1e-2):
        self.rls = RLS(order, lam, sigma)
        self.order = int(order)
        self.hist = np.zeros(self.order)  # [x_{n-1}, ..., x_{n-p}]
        self.count = 0

    def _push(self, x):
        self.hist = np.concatenate([[x], self.hist[:-1]])
        self.count += 1

    def update(self, x: float) -> float:
        x = float(x)
        if self.count < self.order:  # no full regressor yet: pass the sample through
            self._push(x)
            return x
        U = self.hist.copy()
        y = float(self.rls.predict(U))
        self.rls.update(U, x)
        self._push(x)
        return y

    def _model(self):
        return self.rls.W

    def predict(self, horizon: int = 1) -> float:
        """x̂_{n+h}: iterate x̂_{k+1} = Wᴴ [x_k, …, x_{k−p+1}] from the last samples."""
        if self.count < self.order:
            return float(self.hist[0])
        W = self._model()
        h = self.hist.copy()
        y = h[0]
        for _ in range(int(horizon)):
            y = float(W @ h)
            h = np.concatenate([[y], h[:-1]])
        return y


class SwitchingPredictor(ARPredictor):
    """The thesis's switching RLS predictor (I7).

    Two models: ``previous`` predicts (frozen), ``current`` is the RLS updated every
    sample.  If |x_n − previousᴴ U_n| > threshold, previous ← current.
    """

    switching = True

    def __init__(
        self, order: int = 4, lam: float = 0.99, sigma: float = 1e-2, threshold: float = 1.0
    ):
        super().__init__(order, lam, sigma)
        if not threshold > 0:
            raise ConfigError(f"switching predictor: threshold must be > 0, got {threshold!r}")
        self.threshold = float(threshold)
        self.previous = np.zeros(self.order)
        self.switches = 0

    def update(self, x: float) -> float:
        x = float(x)
        if self.count < self.order:
            self._push(x)
            return x
        U = self.hist.copy()
        y = float(self.previous @ U)  # the previous model predicts
        self.rls.update(U, x)  # the current model learns in the background
        if abs(x - y) > self.threshold:  # prediction error too large: switch models
            self.previous = self.rls.W.copy()
            self.switches += 1
        self._push(x)
        return y

    def _model(self):
        return self.previous


@njit(cache=True)
def _filter_nb(x, order, lam, sigma, threshold, switching):
    """Batch AR prediction of x (N,), the same equations as the classes (one channel)."""
    n = x.shape[0]
    p = order
    W = np.zeros(p)
    Wp = np.zeros(p)
    P = np.eye(p) / sigma
    h = np.zeros(p)
    out = np.empty(n)
    PU = np.empty(p)
    UP = np.empty(p)
    switches = 0
    for k in range(n):
        xk = x[k]
        if k < p:
            out[k] = xk
        else:
            # prediction by the model in use
            y = 0.0
            for i in range(p):
                y += (Wp[i] if switching else W[i]) * h[i]
            # K = P U / (λ + Uᴴ P U)
            den = lam
            for i in range(p):
                s = 0.0
                for j in range(p):
                    s += P[i, j] * h[j]
                PU[i] = s
                den += h[i] * s
            # ξ = d − Wᴴ U
            xi = xk
            for i in range(p):
                xi -= W[i] * h[i]
            # W ← W + K ξ*;  P ← (P − K Uᴴ P) / λ   (Uᴴ P computed as is: assuming P
            # symmetric would let round-off asymmetry grow)
            for j in range(p):
                s = 0.0
                for i in range(p):
                    s += h[i] * P[i, j]
                UP[j] = s
            for i in range(p):
                Ki = PU[i] / den
                W[i] += Ki * xi
                for j in range(p):
                    P[i, j] = (P[i, j] - Ki * UP[j]) / lam
            if switching and abs(xk - y) > threshold:
                for i in range(p):
                    Wp[i] = W[i]
                switches += 1
            out[k] = y
        # shift the history: h = [x_k, x_{k-1}, ...]
        for i in range(p - 1, 0, -1):
            h[i] = h[i - 1]
        h[0] = xk
    return out, switches


def filter_signal(x, order=4, lam=0.99, sigma=1e-2, threshold=None):
    """Batch one-step AR prediction of a signal (N,) or (N, m) (channels independent).

    ``threshold=None``: plain RLS (I6); a number: the switching predictor (I7).
    Returns the predictions, shaped like x.
    """
    _check(order, lam, sigma)
    x = np.asarray(x, dtype=float)
    sw = threshold is not None
    if sw and not threshold > 0:
        raise ConfigError(f"switching predictor: threshold must be > 0, got {threshold!r}")
    th = float(threshold) if sw else 0.0
    if x.ndim == 1:
        return _filter_nb(np.ascontiguousarray(x), int(order), float(lam), float(sigma), th, sw)[0]
    cols = [
        _filter_nb(np.ascontiguousarray(x[:, j]), int(order), float(lam), float(sigma), th, sw)[0]
        for j in range(x.shape[1])
    ]
    return np.stack(cols, axis=1)


SwitchingRLS = SwitchingPredictor
