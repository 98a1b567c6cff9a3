"""Laws of the training side's loss terms, checked on a grid (run by `make test-training`).

    python training/test_common.py      # exit 1 on the first failed law
"""

import math

import torch

import common


def check_eta_loss():
    k = torch.full((7,), 2.0)
    eta = torch.tensor([0.25, 0.5, 0.8, 1.0, 1.25, 2.0, 4.0])
    loss = common.eta_loss(eta * k, k)
    want = eta ** 2 + eta ** -2 - 2
    assert torch.allclose(loss, want, rtol=1e-5), (loss, want)
    # Symmetric in ln eta, zero only at eta = 1.
    assert torch.allclose(loss, loss.flip(0), rtol=1e-5), loss
    assert loss[3] == 0 and bool((loss[[0, 1, 2, 4, 5, 6]] > 0).all())


def check_stability_penalty():
    margin = 0.15
    lo = common.ETA_STABLE[0] * math.exp(margin)
    hi = common.ETA_STABLE[1] * math.exp(-margin)
    k = torch.full((401,), 3.0)
    eta = torch.logspace(math.log10(0.2), math.log10(5.0), 401)
    p = common.stability_penalty(common.log_eta(eta * k, k), margin)
    inside = (eta > lo * 1.001) & (eta < hi / 1.001)
    outside = (eta < lo / 1.001) | (eta > hi * 1.001)
    assert bool((p[inside] == 0).all()), "penalty inside the narrowed stability interval"
    assert bool((p[outside] > 0).all()), "no penalty outside the narrowed stability interval"
    # It is the squared ln-distance to the nearest bound.
    below = eta < lo
    want = torch.log(lo / eta[below]) ** 2
    assert torch.allclose(p[below], want, rtol=1e-4, atol=1e-7), (p[below], want)
    # Non-decreasing away from the interval on both sides.
    assert bool((p[below][1:] <= p[below][:-1]).all())
    above = eta > hi
    assert bool((p[above][1:] >= p[above][:-1]).all())
    # Gradients are finite at k_hat = 0.
    kh = torch.zeros(1, requires_grad=True)
    common.stability_penalty(common.log_eta(kh, torch.ones(1)), margin).sum().backward()
    assert torch.isfinite(kh.grad).all()


if __name__ == "__main__":
    check_eta_loss()
    check_stability_penalty()
    print("test_common: eta loss and stability penalty laws hold")
