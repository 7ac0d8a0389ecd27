"""What the paper reports: Tables 3 and 4, the controllers' names, Table 2's adaptation gains."""

from __future__ import annotations

from .params import RigParams

# (peak error, RMSE) in N, Table 3 (random position disturbance) and Table 4 (step)
PAPER_TABLES: dict[str, dict[str, tuple[float, float]]] = {
    "random": {"pid_vf": (2435.7, 858.675), "backstepping": (2215.9, 654.325),
               "abc": (1995.6, 603.215), "nafbc": (1405.2, 445.389)},
    "step": {"pid_vf": (3952.3, 1160.837), "backstepping": (3743.8, 1070.723),
             "abc": (2914.6, 957.904), "nafbc": (2610.5, 909.292)},
}
LABELS = {"pid_vf": "PID + VF", "backstepping": "Backstepping", "abc": "ABC", "nafbc": "NAFBC"}
PAPER_ALGORITHMS = tuple(LABELS)  # the paper's four laws, in its order


# Table 2's adaptation gains, in the paper's units: eqs. (31)-(33) and (40) with its errors
# e1 (N), e2 (m/s), e3 (Pa); its gamma_1 and gamma_3 are the text's gamma_4 and gamma_5
TABLE2_ADAPTATION = {"gamma2": 3.5e4, "gamma4": 2e-11, "gamma5": 6e-12,
                     "phi1": 0.01, "phi2": 50.0, "phi3": 150.0}
TABLE2_ROBUST = (500.0, 300.0, 200.0)  # F1 (N/s), F2 (m/s^2), F3 (Pa/s): e1, e2, e3 units


def table2_relative_rates(rig: RigParams, eps: tuple[float, float, float]) -> dict[str, float]:
    """Table 2's gains as the relative rates (1/s) of core/controllers.py's schema: the
    speed of each estimate under the paper's own law, as a fraction of its nominal value (of
    F_j for a fuzzy weight) per second, with its regressor signal at the rig's rating and its
    error at the boundary layer ``eps`` (eps1 N, eps2 N/s, eps3 N/s^2) in the paper's units:
    e1 = eps1, e2 = eps2 / k_f, e3 = eps3 / (k_f theta_1)."""
    c = rig.load_cylinder
    kf = rig.sensor_stiffness
    stiffness = 4.0 * c.bulk_modulus / c.total_volume
    theta1, theta2 = c.piston_area / c.moving_mass, c.viscous_damping / c.moving_mass
    theta4, theta5 = stiffness * c.piston_area, stiffness * c.leakage_coefficient
    v_ref, p_ref = rig.valve.rated_flow / c.piston_area, c.supply_pressure
    e1, e2, e3 = eps[0], eps[1] / kf, eps[2] / (kf * theta1)
    g = TABLE2_ADAPTATION
    f1, f2, f3 = TABLE2_ROBUST
    return {
        "rate_theta2": g["gamma2"] * e2 * v_ref / theta2,  # the e2 x2 part of eq. (31)
        "rate_theta4": g["gamma4"] * e3 * v_ref / theta4,
        "rate_theta5": g["gamma5"] * e3 * p_ref / theta5,
        "rate_xi1": g["phi1"] * e1 / f1,
        "rate_xi2": g["phi2"] * e2 / f2,
        "rate_xi3": g["phi3"] * e3 / f3,
    }
