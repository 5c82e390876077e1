"""Per-frame signal helpers of the motion stages."""

import numpy as np
import pytest

from egogeom.synth.signals import smooth_noise


def test_smooth_noise_is_unit_variance_and_smooth():
    x = smooth_noise(np.random.default_rng(1), 20000, 30.0, 0.5, dims=2)
    assert x.shape == (20000, 2)
    assert float(x.std()) == pytest.approx(1.0, abs=0.1)
    assert float((x[1:] - x[:-1]).abs().max()) < 0.3
