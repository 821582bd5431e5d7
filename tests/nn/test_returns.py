import torch

from md_bench.nn.returns import lambda_return


def naive_lambda_return(reward, value, cont, discount, lam):
    """(1 - lam) sum_n lam^(n-1) G^(n) + lam^(H-t-1) G^(H-t), with n-step returns G^(n) written out."""
    horizon = reward.shape[0]
    out = torch.zeros_like(reward)
    for t in range(horizon):
        def n_step(n, t=t):
            total, disc = torch.zeros_like(reward[0]), torch.ones_like(reward[0])
            for k in range(n):
                total = total + disc * reward[t + k]
                disc = disc * discount * cont[t + k]
            return total + disc * value[t + n]
        steps = horizon - t
        mix = sum((1 - lam) * lam ** (n - 1) * n_step(n) for n in range(1, steps))
        out[t] = mix + lam ** (steps - 1) * n_step(steps)
    return out


def test_matches_the_n_step_mixture_with_continuation_flags():
    torch.manual_seed(0)
    horizon, n = 6, 5
    reward = torch.randn(horizon, n, dtype=torch.float64)
    value = torch.randn(horizon + 1, n, dtype=torch.float64)
    cont = (torch.rand(horizon, n) > 0.3).double()
    got = lambda_return(reward, value, cont, 0.9, 0.8)
    torch.testing.assert_close(got, naive_lambda_return(reward, value, cont, 0.9, 0.8))


def test_lambda_one_is_the_monte_carlo_return_with_bootstrap():
    reward = torch.tensor([1.0, 2.0, 3.0])
    value = torch.tensor([0.0, 0.0, 0.0, 10.0])
    got = lambda_return(reward, value, torch.ones(3), 1.0, 1.0)
    torch.testing.assert_close(got, torch.tensor([16.0, 15.0, 13.0]))


def test_lambda_zero_is_one_step_td():
    reward = torch.tensor([1.0, 2.0])
    value = torch.tensor([5.0, 7.0, 11.0])
    got = lambda_return(reward, value, torch.tensor([1.0, 0.0]), 0.5, 0.0)
    torch.testing.assert_close(got, torch.tensor([1.0 + 0.5 * 7.0, 2.0]))  # cont 0 drops the bootstrap


def test_terminal_cuts_everything_after_it():
    reward = torch.tensor([1.0, 2.0, 100.0])
    value = torch.tensor([0.0, 0.0, 50.0, 50.0])
    got = lambda_return(reward, value, torch.tensor([1.0, 0.0, 1.0]), 0.9, 0.95)
    # R_1 = 2 (terminal); R_0 = 1 + 0.9 * (0.05 * v_1 + 0.95 * R_1) with v_1 = 0.
    torch.testing.assert_close(got[:2], torch.tensor([1.0 + 0.9 * 0.95 * 2.0, 2.0]))
