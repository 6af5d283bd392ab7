"""State estimation: the square-root Kalman filter of :mod:`jaxnav.estimation.srkf`.

The filter carries a mean and a lower-triangular covariance factor and does
every update with one QR factorisation (thesis Appendix B §7.7; Bierman
1977; Grewal & Andrews §6.5).
"""

from jaxnav.estimation.srkf import (
    FilterResult,
    Innovation,
    SRKFState,
    from_covariance,
    measurement_update,
    run_filter,
    time_update,
    to_covariance,
)

__all__ = [
    "SRKFState",
    "Innovation",
    "FilterResult",
    "time_update",
    "measurement_update",
    "run_filter",
    "to_covariance",
    "from_covariance",
]
