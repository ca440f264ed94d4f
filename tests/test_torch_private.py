"""The private PyTorch calls of nbdi.rl.torch_private still do what their public equivalents
do: a PyTorch release that changes one fails here."""

from __future__ import annotations

import torch

from nbdi.rl.torch_private import fused_adam_step, relu_backward


def test_relu_backward_is_the_relu_gradient():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 64, 33, generator=g)
    grad = torch.randn(2, 64, 33, generator=g)
    out = x.relu()
    torch.testing.assert_close(relu_backward(grad, out), grad * (out > 0), rtol=0, atol=0)
    xr = x.clone().requires_grad_(True)
    xr.relu().backward(grad)
    torch.testing.assert_close(relu_backward(grad, out), xr.grad, rtol=0, atol=0)
    low = relu_backward(grad.bfloat16(), out.bfloat16())
    assert low.dtype == torch.bfloat16
    torch.testing.assert_close(low, (grad * (out > 0)).bfloat16(), rtol=0, atol=0)


def test_fused_adam_step_is_adam_step():
    """The same parameters and state as ``opt.step()`` over several steps; the first step
    (no state yet) and options the kernel call does not cover go through ``opt.step()``."""
    g = torch.Generator().manual_seed(0)
    ref = [torch.randn(7, 5, generator=g), torch.randn(5, generator=g)]
    ours = [t.clone() for t in ref]
    opt_ref = torch.optim.Adam(ref, lr=1e-2, betas=(0.8, 0.99), eps=1e-6, fused=True)
    opt = torch.optim.Adam(ours, lr=1e-2, betas=(0.8, 0.99), eps=1e-6, fused=True)
    for _ in range(5):
        grads = [torch.randn(t.shape, generator=g) for t in ref]
        for a, b, grad in zip(ref, ours, grads):
            a.grad, b.grad = grad.clone(), grad.clone()
        opt_ref.step()
        fused_adam_step(opt)
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        for key in ("exp_avg", "exp_avg_sq", "step"):
            torch.testing.assert_close(opt.state[a][key], opt_ref.state[b][key], rtol=0, atol=0)
    plain = [torch.zeros(3, requires_grad=True)]
    plain_opt = torch.optim.Adam(plain, lr=0.1, amsgrad=True)
    plain[0].grad = torch.ones(3)
    fused_adam_step(plain_opt)  # not fused, amsgrad: opt.step()
    assert torch.allclose(plain[0].detach(), torch.full((3,), -0.1))
