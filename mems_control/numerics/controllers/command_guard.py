"""What a controller may emit beyond its law: the slew-rate limit and the watchdog's safe command.

Both controllers (`hinf`, `adaptive_fuzzy`) pass every command through `SlewRateLimit` after
their saturation, so the law's own record of the applied input (the H∞ NaN fallback, the
adaptive g-law) is the slewed value. The controller node's watchdog asks `safe_value` for the
command of its safe state and passes it through the same limit (`external_command` of each
controller). No rclpy here.
"""
import math

SAFE_MODES = ('zero', 'hold')


class SlewRateLimit:
    """Slew-rate limit, then hard bounds, on consecutive commands.

    |u_k − u_{k−1}| ≤ rate·(t_k − t_{k−1}) (rate 0: off), then the hard bounds [lo, hi] (which
    win if a runtime change of u_max left u_{k−1} outside them). `limited` counts the commands
    it changed.
    """

    def __init__(self, rate=0.0):
        self.rate = self.check_rate(rate)
        self.limited = 0
        self.reset()

    @staticmethod
    def check_rate(rate):
        r = float(rate)
        if not (math.isfinite(r) and r >= 0.0):
            raise ValueError(f'slew_rate must be finite and >= 0, got {rate!r}')
        return r

    def reset(self):
        """Forget the previous command (the next one is not limited)."""
        self.last = None              # (t, u) of the last command

    def limit(self, t, u, lo=-math.inf, hi=math.inf):
        t, u = float(t), float(u)
        if self.rate > 0.0 and self.last is not None:
            t0, u0 = self.last
            step = self.rate * max(t - t0, 0.0)
            if u > u0 + step:
                u, self.limited = u0 + step, self.limited + 1
            elif u < u0 - step:
                u, self.limited = u0 - step, self.limited + 1
        u = min(max(u, lo), hi)
        self.last = (t, u)
        return u


def safe_value(mode, u_last, t, t_last, decay):
    """Return the safe command at time t: 0 ('zero') or the decaying last command ('hold').

    'hold' is u_last·exp(−(t − t_last)/τ): u_last the last command computed from an estimate,
    t_last that estimate's stamp, τ = decay.
    """
    if mode == 'zero':
        return 0.0
    return float(u_last) * math.exp(-(t - t_last) / decay)
