"""State estimation: the square-root Kalman filter of :mod:`jaxnav.estimation.srkf`.

The filter carries a mean and a lower-triangular covariance factor and does
every update with one QR factorisation (thesis Appendix B §7.7; Bierman
1977; Grewal & Andrews §6.5).
"""

from jaxnav.estimation import srkf
from jaxnav.estimation.srkf import *  # noqa: F403 (the public names listed in srkf.__all__)

__all__ = list(srkf.__all__)
