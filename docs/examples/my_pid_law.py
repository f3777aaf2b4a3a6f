"""A complete bring-your-own attitude law, in plain Python (see docs/own_law.md).

Computed-torque PID on each axis of Eq. 10, from the controller's nominal model:
    e = X1 - Xd (yaw wrapped),  e' = X2 - Xd',  E' = e  (E clamped to ±e_int_max)
    u = I (-f(x) + Xd'' - kd e' - kp e - ki E)
On the model, the error then obeys e''' + kd e'' + kp e' + ki e = d' (d: the disturbance and
what the model gets wrong). The defaults put all three poles at -20 rad/s,
(s + 20)^3 = s^3 + 60 s^2 + 1200 s + 8000, and the integral removes the steady error that a
constant disturbance or a motor fault leaves. No sliding mode, no adaptation: the point of
comparing it with the paper's laws.

Fly it:
    PYTHONPATH=docs/examples quadftc compare --laws nn_anftsmc my_pid_law:ComputedTorquePID
    PYTHONPATH=docs/examples quadftc run --law my_pid_law:ComputedTorquePID
"""
from __future__ import annotations

import math

from quadftc_sitl.controllers import AttitudeLaw, Gain


class ComputedTorquePID(AttitudeLaw):
    name = "ct_pid"                # the law's name in logs, tables and figures
    title = "CT-PID"               # its title in tables and figures
    param_prefix = "CTPID"         # MAVLink parameters CTPID_KP, CTPID_KI, ...
    GAINS = {                      # every value is range-checked before update() sees it
        "kp": Gain(1200.0, 0.0, 1e5, "proportional gain (1/s^2)"),
        "ki": Gain(8000.0, 0.0, 1e6, "integral gain (1/s^3)"),
        "kd": Gain(60.0, 0.0, 1e3, "derivative gain (1/s)"),
        "e_int_max": Gain(0.05, 0.0, 10.0, "clamp of the error integral (rad s): anti-windup"),
    }
    INTERNALS = ("s", "e_int")     # logged per step, 3 axes each

    def reset(self) -> None:
        self.s = [0.0, 0.0, 0.0]        # kd e' + kp e + ki E, the feedback part
        self.e_int = [0.0, 0.0, 0.0]    # E, the error integral

    def update(self, t, x1, x2, xd, xd_dot, xd_ddot):
        g = self.gains
        f = self.model.f(x2)                     # f(x) of Eq. 10 on the nominal model
        u = [0.0, 0.0, 0.0]
        for k in range(3):
            e = x1[k] - xd[k]
            if k == 2:                           # yaw wraps at ±π
                e = (e + math.pi) % (2 * math.pi) - math.pi
            ed = x2[k] - xd_dot[k]
            lim = g["e_int_max"]
            self.e_int[k] = min(lim, max(-lim, self.e_int[k] + self.dt * e))
            self.s[k] = g["kd"] * ed + g["kp"] * e + g["ki"] * self.e_int[k]
            u[k] = self.model.inertia[k] * (-f[k] + xd_ddot[k] - self.s[k])
        return self._clip(u)                     # finite, inside what the rotors can make

    def internals(self):
        return {"s": tuple(self.s), "e_int": tuple(self.e_int)}
