"""The policies' tanh with numpy's kernel: torch's values to an ulp, torch's gradient, torch's
own path where numpy does not serve, and the one every coop-marl algorithm builds."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import coop_marl  # noqa: E402
from coop_marl.learning import algorithms  # noqa: E402
from coop_marl.learning.activations import Tanh  # noqa: E402


def _ulps(a: torch.Tensor, b: torch.Tensor) -> np.ndarray:
    ia, ib = a.numpy().view(np.int32).astype(np.int64), b.numpy().view(np.int32).astype(np.int64)
    return np.abs(ia - ib)


def _inputs(dtype=torch.float32) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    wide = torch.randn(4096, generator=g, dtype=dtype) * 3
    edges = torch.tensor([0.0, -0.0, 1e-30, -1e-30, 1e-8, 0.5, -0.5, 9.0, -9.0, 20.0, -20.0, 80.0, -80.0], dtype=dtype)
    return torch.cat([wide, edges])


def test_its_values_are_numpy_s_and_within_an_ulp_of_torch_s():
    x = _inputs()
    y = Tanh()(x)
    assert y.dtype == torch.float32 and y.shape == x.shape
    assert np.array_equal(y.numpy(), np.tanh(x.numpy()))  # what the data-only checkpoint's actor computes
    assert _ulps(y, torch.tanh(x)).max() <= 1
    assert torch.equal(torch.signbit(y[-13:-11]), torch.tensor([False, True]))  # tanh(+-0) = +-0
    special = Tanh()(torch.tensor([float("inf"), -float("inf"), float("nan")]))
    assert special[0] == 1.0 and special[1] == -1.0 and torch.isnan(special[2])


def test_float64_is_computed_in_float64():
    x = _inputs(torch.float64)
    y = Tanh()(x)
    assert y.dtype == torch.float64
    np.testing.assert_allclose(y.numpy(), np.tanh(x.numpy()), rtol=0, atol=0)
    assert torch.allclose(y, torch.tanh(x), rtol=1e-15, atol=1e-300)


def test_its_gradient_is_the_finite_difference_one():
    x = (torch.randn(6, 5, dtype=torch.float64) * 2).requires_grad_()
    assert torch.autograd.gradcheck(Tanh(), (x,), eps=1e-6, atol=1e-8)
    assert torch.autograd.gradgradcheck(Tanh(), (x,), eps=1e-6, atol=1e-7)  # the backward is differentiable too


def test_its_gradient_is_torch_s_formula_on_its_output():
    x = _inputs()[:4096].reshape(32, 128).clone().requires_grad_()
    g = torch.randn(x.shape)
    (Tanh()(x) * g).sum().backward()
    y = torch.from_numpy(np.tanh(x.detach().numpy()))
    assert torch.equal(x.grad, torch.ops.aten.tanh_backward(g, y))  # grad * (1 - y^2), as torch.tanh's backward
    ref = x.detach().clone().requires_grad_()
    (torch.tanh(ref) * g).sum().backward()
    assert torch.allclose(x.grad, ref.grad, rtol=1e-5, atol=1e-6) and x.grad.abs().max() > 0.1


def test_without_gradients_the_values_are_the_same_and_nothing_is_recorded():
    x = torch.randn(32, 128, requires_grad=True)
    with_grad = Tanh()(x)
    with torch.no_grad():
        plain = Tanh()(x)
    with torch.inference_mode():
        inferred = Tanh()(x.detach())
    assert with_grad.grad_fn is not None and plain.grad_fn is None and not plain.requires_grad
    assert torch.equal(with_grad.detach(), plain) and torch.equal(plain, inferred)


def test_the_output_is_a_new_tensor_and_a_non_contiguous_input_is_taken():
    x = torch.randn(64, 48)
    before = x.clone()
    y = Tanh()(x.t())  # a transposed view
    assert y.shape == (48, 64) and np.array_equal(y.numpy(), np.tanh(x.t().numpy()))
    y.add_(5.0)
    assert torch.equal(x, before)  # the input was not written through the output


def test_an_output_changed_in_place_before_backward_is_refused_as_torch_refuses_it():
    x = torch.randn(8, requires_grad=True)
    y = Tanh()(x)
    y.mul_(2.0)
    with pytest.raises(RuntimeError, match="modified by an inplace operation"):
        y.sum().backward()


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_other_dtypes_go_through_torch_s_tanh(dtype):
    x = torch.randn(256).to(dtype).requires_grad_()
    y = Tanh()(x)
    assert y.dtype == dtype and torch.equal(y, torch.tanh(x))
    y.sum().backward()
    ref = x.detach().clone().requires_grad_()
    torch.tanh(ref).sum().backward()
    assert torch.equal(x.grad, ref.grad)


def test_a_tensor_numpy_cannot_see_goes_through_torch_s_tanh():
    meta = Tanh()(torch.empty(3, 4, device="meta"))  # no data: numpy could not read it
    assert meta.device.type == "meta" and meta.shape == (3, 4)


@pytest.mark.parametrize("name", ["residual_ppo", "ppo", "residual_mappo_observer", "residual_a2c_observer"])
def test_every_algorithm_builds_its_policy_with_it_and_keeps_it_through_a_save(tmp_path, name):
    spec = algorithms.get(name)
    vec = coop_marl.vector_env("ring4", 1, spec.mode, base=spec.base if spec.mode == "residual" else None,
                               critic_state=spec.critic_state, seed=0)
    try:
        from coop_marl.learning.train import hyperparameters

        _, p = hyperparameters(name, "ring4")
        model = spec.build(vec, {**p, "n_steps": 8, "batch_size": 16}, 0, "cpu")
        tanhs = [m for m in model.policy.modules() if isinstance(m, torch.nn.Tanh | Tanh)]
        assert tanhs and all(type(m) is Tanh for m in tanhs)
        model.save(tmp_path / "model.zip")
        again = spec.load(tmp_path / "model.zip", vec, "cpu")
        assert type(again.policy.activation_fn()) is Tanh
        obs = torch.as_tensor(np.stack([vec.observation_space.sample() for _ in range(4)]))
        with torch.no_grad():
            assert torch.equal(model.policy.get_distribution(obs).distribution.mean,
                               again.policy.get_distribution(obs).distribution.mean)
    finally:
        vec.close()
