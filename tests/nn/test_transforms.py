import math

import torch

from md_bench.nn.transforms import symexp, symlog


def test_symlog_hand_values():
    x = torch.tensor([0.0, math.e - 1, -(math.e - 1), math.e**2 - 1])
    torch.testing.assert_close(symlog(x), torch.tensor([0.0, 1.0, -1.0, 2.0]))


def test_symexp_inverts_symlog_both_ways():
    x = torch.tensor([-1e6, -300.0, -1.5, -1e-4, 0.0, 1e-4, 0.3, 7.0, 1e5], dtype=torch.float64)
    torch.testing.assert_close(symexp(symlog(x)), x)
    y = torch.linspace(-20, 20, 101, dtype=torch.float64)
    torch.testing.assert_close(symlog(symexp(y)), y)
