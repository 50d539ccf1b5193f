"""Losses and metrics against hand-computed values.

Tolerances: the torch losses run in float32 on a handful of non-negative terms (n <= 4, a mean:
at most n + 1 roundings of u32 relative to the result) or through log and lgamma (a few ulp of
each of the <= 4 terms, which are of the result's size here): 16 u32 relative covers both. The
NumPy metrics are float64 on < 10 terms: 16 u64 relative.
"""

import math

import numpy as np
import pytest
import torch
from rounding import U32, U64

from models.losses import gaussian_nll, pinball_loss, student_t_nll
from models.metrics import confusion, f_beta, lead_times, q_risk, quantile_loss, violation_metrics

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

F32 = 16 * U32  # relative, see the module doc
F64 = 16 * U64


def test_pinball_loss_matches_hand_computation():
    pred = torch.tensor([[[0.0, 1.0]], [[2.0, 2.0]]])  # (B=2, h=1, Q=2)
    target = torch.tensor([[1.0], [1.0]])
    # q=0.1: y-yhat = 1 -> 0.1 ; y-yhat=-1 -> 0.9 ; q=0.9: 0 -> 0 ; -1 -> 0.1
    expected = (0.1 + 0.0 + 0.9 + 0.1) / 4
    assert float(pinball_loss(pred, target, (0.1, 0.9))) == pytest.approx(expected, rel=F32)


def test_q_risk_is_twice_quantile_loss_over_abs_target():
    y = np.array([[1.0, -2.0], [3.0, 0.0]])
    y_hat = np.array([[0.0, -2.0], [4.0, 1.0]])
    # q=0.75: QL = 0.75*1, 0, 0.25*1, 0.25*1 -> 1.25 ; sum|y| = 6
    assert q_risk(y, y_hat, 0.75) == pytest.approx(2 * 1.25 / 6, rel=F64)
    assert quantile_loss(np.array(2.0), np.array(0.0), 0.3) == pytest.approx(0.6, rel=F64)


def test_confusion_precision_recall_f3_on_hand_made_case():
    pred = np.array([1, 1, 1, 0, 0, 1, 0, 0], bool)
    actual = np.array([1, 1, 0, 1, 0, 1, 0, 0], bool)
    assert confusion(pred, actual) == (3, 1, 1, 3)
    p, r = 3 / 4, 3 / 4
    assert f_beta(p, r) == pytest.approx(10 * p * r / (9 * p + r), rel=F64)
    assert f_beta(0.0, 0.0) == 0.0
    n = len(pred)
    m = violation_metrics(
        pred, actual, pred, -np.ones(n), -np.ones(n), np.zeros(n, int), np.arange(n), 1.0
    )
    assert (m.tp, m.fp, m.fn, m.tn) == (3, 1, 1, 3)
    assert m.precision == pytest.approx(0.75, rel=F64) and m.recall == pytest.approx(0.75, rel=F64)
    assert m.f3 == pytest.approx(0.75, rel=F64)


def test_lead_time_counts_the_warning_run_before_each_onset():
    # one episode, origins 0..7; metric crosses 0 between origin 4 and 5 (onset at step 5)
    y_now = np.array([-3, -2, -1.5, -1, -0.5, 0.5, 1, -1.0])
    y_next = np.r_[y_now[1:], -1.0]
    warn = np.array([0, 0, 1, 1, 1, 1, 1, 0], bool)  # warnings from origin 2
    times, n = lead_times(warn, y_now, y_next, np.zeros(8, int), np.arange(8), dt_s=0.5)
    assert n == 1
    assert times == [3 * 0.5]  # onset at step 5, first warning at origin 2
    # a warning run broken at the origin just before the onset: missed
    warn2 = np.array([0, 0, 1, 1, 0, 1, 1, 0], bool)
    times2, _ = lead_times(warn2, y_now, y_next, np.zeros(8, int), np.arange(8), dt_s=0.5)
    assert times2 == []


def test_lead_time_runs_do_not_cross_episode_boundaries():
    y_now = np.array([-1.0, -1.0, -1.0, -0.5])
    y_next = np.array([-1.0, -1.0, -0.5, 0.5])
    warn = np.ones(4, bool)
    times, n = lead_times(warn, y_now, y_next, np.array([0, 0, 1, 1]), np.array([5, 6, 0, 1]), 1.0)
    assert n == 1 and times == [2.0]


def test_gaussian_and_student_t_nll_match_closed_forms():
    y, mu, s = torch.tensor([1.0]), torch.tensor([0.0]), torch.tensor([2.0])
    expected = 0.5 * 0.25 + math.log(2.0) + 0.5 * math.log(2 * math.pi)
    assert float(gaussian_nll(y, mu, s)) == pytest.approx(expected, rel=F32)
    nu = torch.tensor([3.0])
    dist = torch.distributions.StudentT(nu, mu, s)
    assert float(student_t_nll(y, mu, s, nu)) == pytest.approx(float(-dist.log_prob(y)), rel=F32)
