"""Hypothesis strategies: random proper SISO systems, stable or not, lightly damped or not."""

import numpy as np
from hypothesis import strategies as st

from piezoctl.lti.system import DelayTF


@st.composite
def systems(draw, max_order=3, allow_unstable=True, zeta_min=1e-3):
    order = draw(st.integers(1, max_order))
    poles = []
    while len(poles) < order:
        wn = 10 ** draw(st.floats(-1, 3))
        sign = -1 if (allow_unstable and draw(st.booleans()) and draw(st.booleans())) else 1
        if order - len(poles) >= 2 and draw(st.booleans()):
            z = 10 ** draw(st.floats(np.log10(zeta_min), 0))
            z = min(z, 0.999)
            re, im = -sign * z * wn, wn * np.sqrt(1 - z * z)
            poles += [complex(re, im), complex(re, -im)]
        else:
            poles.append(complex(-sign * wn, 0))
    nz = draw(st.integers(0, order))
    zeros = [-sgn * 10 ** draw(st.floats(-1, 3)) for sgn in
             [draw(st.sampled_from([1, -1])) for _ in range(nz)]]
    gain = draw(st.sampled_from([-1, 1])) * 10 ** draw(st.floats(-1, 2))
    den = np.real(np.poly(poles))
    num = gain * np.real(np.poly(zeros)) if zeros else np.array([gain])
    # scale the gain to the DC level so |P| is of order 1 to 100 somewhere
    return DelayTF(num * abs(den[-1] / num[-1]), den)
