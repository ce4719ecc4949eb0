"""mpn.Dmp on numpy arrays, and the torch autograd wrapper against finite differences."""

import numpy as np
import pytest

import mpn


def params(rng, b=3, d=7, k=25):
    return rng.normal(size=(b, d)), rng.normal(size=(b, d)), rng.normal(size=(b, d, k))


def test_rollout_starts_at_y0_and_converges_to_the_goal():
    dmp = mpn.Dmp(dofs=2, basis=10, steps=400, dt=0.01, tau=1.0)
    y0, goal = np.zeros((1, 2)), np.array([[1.0, -2.0]])
    y = dmp.rollout(y0, goal, np.zeros((1, 2, 10)))
    assert y.shape == (1, 400, 2) and y.dtype == np.float64
    assert np.allclose(y[0, 0], 0.0) and np.allclose(y[0, -1], goal[0], atol=1e-3)


def test_fit_then_rollout_reproduces_a_demonstration():
    dmp = mpn.Dmp()
    t = np.linspace(0, 1, dmp.steps)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5  # min-jerk: the goal differs from the start
    demo = np.stack([j + (j + 1) * s + 0.1 * np.sin(2 * np.pi * t) for j in range(7)], -1)[None]
    y0, goal, w = dmp.fit(demo)
    assert y0.shape == (1, 7) and goal.shape == (1, 7) and w.shape == (1, 7, 25)
    assert np.abs(dmp.rollout(y0, goal, w) - demo).max() < 0.02
    assert repr(dmp) == "Dmp(dofs=7, basis=25, steps=200, dt=0.025)"


def test_vjp_matches_finite_differences():
    rng = np.random.default_rng(0)
    dmp = mpn.Dmp(dofs=2, basis=4, steps=30, dt=0.02)
    y0, goal, w = params(rng, 2, 2, 4)
    grad = rng.normal(size=(2, 30, 2))
    gy, gg, gw = dmp.rollout_vjp(y0, goal, w, grad)
    f = lambda a, b, c: float((dmp.rollout(a, b, c) * grad).sum())  # noqa: E731
    eps = 1e-6
    for g, which in ((gy, 0), (gg, 1), (gw, 2)):
        args = [y0, goal, w]
        num = np.zeros_like(args[which])
        for idx in np.ndindex(num.shape):
            plus = [a.copy() for a in args]
            minus = [a.copy() for a in args]
            plus[which][idx] += eps
            minus[which][idx] -= eps
            num[idx] = (f(*plus) - f(*minus)) / (2 * eps)
        assert np.allclose(g, num, atol=1e-5), which


def test_bad_inputs_are_value_errors():
    dmp = mpn.Dmp(dofs=2, basis=3, steps=10, dt=0.05, tau=1.0)
    rng = np.random.default_rng(1)
    y0, goal, w = params(rng, 2, 2, 3)
    with pytest.raises(ValueError, match="weights"):
        dmp.rollout(y0, goal, w[:, :, :2])
    with pytest.raises(ValueError, match="goal"):
        dmp.rollout(y0, goal[:1], w)
    with pytest.raises(ValueError, match="non-finite"):
        dmp.rollout(y0 * np.nan, goal, w)
    with pytest.raises(ValueError, match="numeric"):
        dmp.rollout("y0", goal, w)
    with pytest.raises(ValueError, match="demo"):
        dmp.fit(np.zeros((1, 9, 2)))
    with pytest.raises(ValueError, match="ridge"):
        dmp.fit(np.zeros((1, 10, 2)), ridge=-1.0)
    with pytest.raises(ValueError, match="dt"):
        mpn.Dmp(dt=-1.0)
    with pytest.raises(ValueError, match="unstable"):
        mpn.Dmp(dt=0.05, tau=0.05)
    with pytest.raises(ValueError, match="basis"):
        mpn.Dmp(basis=0)


def test_torch_autograd_function_against_finite_differences():
    torch = pytest.importorskip("torch")
    from mpn.torch import dmp_rollout

    dmp = mpn.Dmp(dofs=2, basis=3, steps=20, dt=0.03)
    g = torch.Generator().manual_seed(0)
    y0 = torch.randn(2, 2, dtype=torch.float64, generator=g, requires_grad=True)
    goal = torch.randn(2, 2, dtype=torch.float64, generator=g, requires_grad=True)
    w = torch.randn(2, 2, 3, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b, c: dmp_rollout(dmp, a, b, c), (y0, goal, w))
    y = dmp_rollout(dmp, y0.float(), goal.float(), w.float())
    assert y.dtype == torch.float32 and y.shape == (2, 20, 2)
