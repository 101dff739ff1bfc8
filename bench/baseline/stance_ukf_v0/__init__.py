"""The stance UKF as it was before issue 24 (frozen): `Estimator` is the baseline that
bench/estimator.py times beside the current one and tests/test_estimator_exactness.py
compares with it."""
from .estimator import Estimator  # noqa: F401
