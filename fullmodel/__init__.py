"""The full (layer-resolved) 3D model: ρ(x, y, z, t), Stokes flow with the
ρ-dependent stress, and the free surface z = h(x, y, t) (MODEL.md)."""

from common import logs as _logs

from . import compat as _compat  # refuses another dolfinx release, clearly

_logs.configure()
_compat.check_dolfinx_version()
