"""A complete bring-your-own attitude law, in plain Python (see docs/own_law.md).

Computed-torque PD on each axis of Eq. 10, from the controller's nominal model:
    e = X1 - Xd (yaw wrapped),  e' = X2 - Xd'
    u = I (-f(x) + Xd'' - kd e' - kp e)
so the model's closed loop is e'' + kd e' + kp e = d (a damped oscillator driven by the
disturbance and the model mismatch: no robustness term, which is the point of comparing it).

Fly it:
    PYTHONPATH=docs/examples quadftc compare --laws my_pd_law:ComputedTorquePD
    PYTHONPATH=docs/examples quadftc run --law my_pd_law:ComputedTorquePD
"""
from __future__ import annotations

import math

from quadftc_sitl.controllers import AttitudeLaw, Gain


class ComputedTorquePD(AttitudeLaw):
    name = "ct_pd"                 # the law's name in logs, tables and figures
    title = "CT-PD"                # its title in tables and figures
    param_prefix = "CTPD"          # MAVLink parameters CTPD_KP, CTPD_KD
    GAINS = {
        "kp": Gain(100.0, 0.0, 1e4, "proportional gain (1/s²)"),
        "kd": Gain(20.0, 0.0, 1e3, "derivative gain (1/s)"),
    }
    INTERNALS = ("s",)             # logged per step; "s" here is kd e' + kp e

    def reset(self) -> None:
        self.s = [0.0, 0.0, 0.0]

    def update(self, t, x1, x2, xd, xd_dot, xd_ddot):
        kp, kd = self.gains["kp"], self.gains["kd"]
        f = self.model.f(x2)                     # f(x) of Eq. 10 on the nominal model
        u = [0.0, 0.0, 0.0]
        for k in range(3):
            e = x1[k] - xd[k]
            if k == 2:
                e = (e + math.pi) % (2 * math.pi) - math.pi
            ed = x2[k] - xd_dot[k]
            self.s[k] = kd * ed + kp * e
            u[k] = self.model.inertia[k] * (-f[k] + xd_ddot[k] - self.s[k])
        return self._clip(u)                     # finite, inside what the rotors can make

    def internals(self):
        return {"s": tuple(self.s)}
