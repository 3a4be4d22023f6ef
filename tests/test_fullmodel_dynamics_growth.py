"""The transverse growth rate λ(ky) of an x-uniform layer, full model against the
reduced dispersion relation (comparison.growth), both closures.

State: δ0 = 1.7, h0 = 1.9 (A0 = 0.396 full, 0.395 reduced), αy = 0.5, G = 0.
Measured (nz = 6, 12 cells per half wavelength; nz 4 → 8 changes λ by < 5 %):

| closure | ky | full λ | reduced λ | difference |
|---|---|---|---|---|
| paper | 0.1 | 0.01431 | 0.01493 | 4.2 % |
| paper | 0.2 | 0.03612 | 0.04276 | 15.5 % |
| traction_free | 0.1 | 0.01734 | 0.01818 (α1 - αy/2η) | 4.6 % (16 % from the paper α1's 0.01493) |

The difference shrinks as ky → 0 (by 3.7 from ky = 0.2 to 0.1; O(ky²) corrections
give 4), as the long-wave theory requires.
"""

import pytest

from common.ansatz import amplitude_roots
from comparison.growth import reduced_transverse_growth as reduced
from comparison.growth import transverse_growth as measure

pytestmark = pytest.mark.slow  # 3D growth-rate runs

H0, DELTA, ALPHA_Y = 1.9, 1.7, 0.5


def _rates(ky, closure, t_end=80.0):
    full = measure(ky, closure, h0=H0, delta0=DELTA, alpha_y=ALPHA_Y, nz=6, ny=12,
                   amplitude=1e-3, t_end=t_end, dt_max=2.0)
    A0 = max(amplitude_roots(H0, DELTA))
    shift = -0.5 if closure == "traction_free" else 0.0
    return (full, reduced(ky, h0=H0, A0=A0, delta0=DELTA, alpha_y=ALPHA_Y, alpha1_shift=shift),
            reduced(ky, h0=H0, A0=A0, delta0=DELTA, alpha_y=ALPHA_Y))


@pytest.mark.serial
def test_transverse_growth_rate_against_the_reduced_dispersion_relation():
    full1, red1, _ = _rates(0.1, "paper")
    full2, red2, _ = _rates(0.2, "paper")
    for full in (full1, full2):
        assert full["sign_kept"] and full["lambda_change"] < 0.01 * full["lambda"]
    d1, d2 = abs(full1["lambda"] / red1 - 1), abs(full2["lambda"] / red2 - 1)
    assert d1 < 0.08 and d2 / d1 > 2.0  # converges to the reduced rate as ky → 0
    assert full2["lambda"] > full1["lambda"] > 0  # a growing band at long waves

    # traction_free: the full model follows the reduced model with its own α1 = α1 - αy/2η.
    full_tf, red_tf, red_paper_alpha1 = _rates(0.1, "traction_free")
    assert abs(full_tf["lambda"] / red_tf - 1) < 0.08
    assert abs(full_tf["lambda"] - red_tf) < abs(full_tf["lambda"] - red_paper_alpha1) / 2
