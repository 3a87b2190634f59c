"""filterpy's unscented Kalman filter with its process model applied to all sigma points at once (numpy), and
Van der Merwe's scaled sigma points built without a Python loop (filterpy's weights). filterpy's own filter
evaluates the models one sigma point at a time in Python, which dominates the cost of a sample. Split out of
twin.estimation.estimator.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.linalg.lapack import dpotrf


class BatchSigmaPoints(MerweScaledSigmaPoints):
    """Van der Merwe's scaled sigma points (filterpy's weights), built without a Python loop."""

    def sigma_points(self, x, P):
        lam = self.alpha ** 2 * (self.n + self.kappa) - self.n
        U, info = dpotrf((lam + self.n) * P, lower=0, clean=1)
        if info != 0:  # not positive definite (round-off): symmetrise and regularise
            Ps = 0.5 * (P + P.T) + 1e-12 * np.eye(self.n)
            U, info = dpotrf((lam + self.n) * Ps, lower=0, clean=1)
            if info != 0:
                raise np.linalg.LinAlgError("state covariance is not positive definite")
        x = np.asarray(x, dtype=float)
        return np.vstack([x, x + U, x - U])  # rows of U: U^T U = (lam + n) P


class BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the process model applied to all sigma points at once."""

    fx_batch = None  # set by RockingEstimator

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx_batch(sigmas, dt)


__all__ = ["BatchSigmaPoints", "BatchUKF"]
