"""Write the cell open-circuit-voltage curve shipped as envs/components/ocv_lg_m50_nmc811_chen2020.csv.

    PYTHONPATH=. python docs/tools/make_ocv_curve.py

Cell: LG M50 (21700, NMC811 positive, graphite-SiOx negative, 5 Ah), parameterised by
C.-H. Chen, F. Brosa Planella, K. O'Regan, D. Gastol, W. D. Widanage and E. Kendrick, "Development of
Experimental Techniques for Parameterization of Multi-scale Lithium-ion Battery Models",
J. Electrochem. Soc. 167 (2020) 080534. The electrode open-circuit potentials are the paper's fits as
published in PyBaMM (BSD-3-Clause, PyPI ``pybamm`` 24.1, ``pybamm/input/parameters/lithium_ion/Chen2020.py``:
``nmc_LGM50_ocp_Chen2020``, ``graphite_LGM50_ocp_Chen2020``), written out below so nothing is downloaded.
The cell's open-circuit voltage at state of charge z is U_p(y(z)) - U_n(x(z)), with the stoichiometry
windows of the paper: negative x from 0.0279 (z = 0) to 0.9014 (z = 1), positive y from 0.9084 to 0.2661
(PyBaMM's fully charged concentrations give x = 29866 / 33133 = 0.9014, y = 17038 / 63104 = 0.270).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

X0, X100 = 0.0279, 0.9014        # negative electrode stoichiometry at SoC 0 and 1 (Chen et al. 2020)
Y0, Y100 = 0.9084, 0.2661        # positive electrode


def u_negative(x):
    return (1.9793 * np.exp(-39.3631 * x) + 0.2482 - 0.0909 * np.tanh(29.8538 * (x - 0.1234))
            - 0.04478 * np.tanh(14.9159 * (x - 0.2769)) - 0.0205 * np.tanh(30.4444 * (x - 0.6103)))


def u_positive(y):
    return (-0.8090 * y + 4.4875 - 0.0428 * np.tanh(18.5138 * (y - 0.5542))
            - 17.7326 * np.tanh(15.7890 * (y - 0.3117)) + 17.5842 * np.tanh(15.9308 * (y - 0.3120)))


def cell_ocv_v(soc):
    soc = np.asarray(soc, dtype=np.float64)
    return u_positive(Y0 + soc * (Y100 - Y0)) - u_negative(X0 + soc * (X100 - X0))


def main() -> None:
    soc = np.round(np.linspace(0.0, 1.0, 51), 6)
    v = cell_ocv_v(soc)
    out = Path(__file__).resolve().parents[2] / "envs" / "components" / "ocv_lg_m50_nmc811_chen2020.csv"
    lines = ["soc,cell_ocv_v"] + [f"{s:.2f},{u:.5f}" for s, u in zip(soc, v)]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}: {v.min():.3f}-{v.max():.3f} V, mean {float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(soc))):.4f} V")


if __name__ == "__main__":
    main()
