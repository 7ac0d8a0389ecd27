"""The paper's four laws and ``abc_beta`` as plugins, registered in setup.py's entry points
like any other (group ``ehfls_ros.controllers``, core/laws.py)."""

from __future__ import annotations

from .controllers import Backstepping, BacksteppingGains, PidVf, PidVfGains
from .laws import LawSpec
from .params import RigParams

# the tuning boxes (log10 search, docs/tuning.md)
_STRUCTURE = {
    "k1": (10.0, 3000.0), "k2": (10.0, 3000.0), "k3": (10.0, 3000.0),
    "c2": (1e-1, 1e7), "c3": (1e-1, 1e7),
    "f1": (1.0, 1e6), "f2": (1e2, 1e9), "f3": (1e3, 1e12),
}
# adaptation: relative rates in 1/s (core/controllers.adaptation_gains), the same box for all
_RATE = (1e-4, 1e3)
_ADAPTIVE = {"rate_theta2": _RATE, "rate_theta4": _RATE, "rate_theta5": _RATE}
_FUZZY = {"rate_xi1": _RATE, "rate_xi2": _RATE, "rate_xi3": _RATE}


def _pid_vf(rig: RigParams, gains: PidVfGains) -> PidVf:
    return PidVf(rig, gains)


def _backstepping(rig: RigParams, gains: BacksteppingGains) -> Backstepping:
    return Backstepping(rig, gains, adaptive=False, fuzzy=False, algorithm="backstepping")


def _abc(rig: RigParams, gains: BacksteppingGains) -> Backstepping:
    return Backstepping(rig, gains, adaptive=True, fuzzy=False, algorithm="abc")


def _abc_beta(rig: RigParams, gains: BacksteppingGains) -> Backstepping:
    return Backstepping(rig, gains, adaptive=True, fuzzy=False, algorithm="abc_beta",
                        stiffness=True)


def _nafbc(rig: RigParams, gains: BacksteppingGains) -> Backstepping:
    return Backstepping(rig, gains, adaptive=True, fuzzy=True, algorithm="nafbc")


PID_VF = LawSpec("pid_vf", PidVfGains, _pid_vf,
                 "PID on the force error with disturbance-velocity feedforward",
                 {"kp": (1e-7, 1e-3), "ki": (1e-7, 1e-1), "kd": (1e-11, 1e-5),
                  "kvf": (0.1, 300.0), "krf": (1e-8, 1e-5)}, label="PID + VF")
BACKSTEPPING = LawSpec("backstepping", BacksteppingGains, _backstepping,
                       "weighted backstepping, nominal parameters, smooth robust terms",
                       dict(_STRUCTURE), label="Backstepping")
ABC = LawSpec("abc", BacksteppingGains, _abc,
              "adaptive backstepping: backstepping with adaptive theta_2, theta_4, theta_5",
              {**_STRUCTURE, **_ADAPTIVE}, label="ABC")
NAFBC = LawSpec("nafbc", BacksteppingGains, _nafbc,
                "nonlinear adaptive fuzzy backstepping: ABC with adaptive fuzzy robust terms",
                {**_STRUCTURE, **_ADAPTIVE, **_FUZZY}, label="NAFBC")
ABC_BETA = LawSpec("abc_beta", BacksteppingGains, _abc_beta,
                   "ABC that also estimates theta_6 = 4 beta_e/V_t, the hydraulic stiffness",
                   {**_STRUCTURE, **_ADAPTIVE, "rate_theta6": _RATE,
                    "identification_rate": (1e-2, 1e3)}, label="ABC + beta")
