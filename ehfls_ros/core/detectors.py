"""Error detectors: what a servo-hydraulic test controller checks beyond its limits.

Each compares what a channel reads with what it should read, beyond a band for a time (MTS,
Moog and Instron controllers call them error detectors); each trip is an :class:`Event` of
``safety.py`` with its action (indicate / hold / stop). All are evaluated every sample from
the readings the rig's controller has (never the plant's state) and the rig's design model
(``design``: the nominal parameters, not the truth):

- ``following_error``: the force loop's error |r - F| beyond ``following_band`` for
  ``following_time``: the loop does not follow (a valve that ignores its command, a stuck
  spool, a controller that diverged).
- ``force_consistency``: the load cell against the two LVDTs. The specimen is a spring,
  F = k_f (x + x_ex); its stiffness and the load cell's zero are estimated on line by least
  squares over ``consistency_memory`` (a specimen of another stiffness is no fault), and a
  residual F - k_f (x + x_ex) - c beyond ``consistency_band`` for ``consistency_time`` is a
  transducer that disagrees (an offset, a drift, a clipped load cell, an LVDT's offset, a
  stuck disturbance LVDT). While the residual is out of its band the estimate is not
  updated, so a fault is not learnt as the specimen's stiffness.
- ``force_noise``: the RMS of the same residual's sample-to-sample change over
  ``noise_window`` beyond ``noise_band``: a noisy load cell or LVDT.
- ``pressure_flow``: the pressure equation (Merritt's continuity, eq. (3)) over a window of
  ``flow_window``: the flow the valve should pass for the voltage it was given (the design
  valve's spool dynamics and flow gain, the drops from both chamber pressures where the
  rig has the transducers, else from P_L) against the flow the measured pressure and
  stroke show, A dx + V_t/(4 beta_e) dP_L + C_t P_L dt. The valve's gain factor and the
  oil's compliance V_t/(4 beta_e) are estimated on line over ``flow_memory`` (air in the
  oil and a worn valve are the rig's state, not a fault); the difference as a fraction of
  the flow beyond ``flow_band`` for ``flow_time`` is: the valve does not pass what it is
  told (a lost command, a dead band, lost flow gain, a stuck spool).
- ``disturbance_consistency``: the disturbance LVDT's second difference over
  ``accel_window`` against its accelerometer's double integral (the same triangular kernel),
  beyond ``accel_band``: a stuck, jumping or offset disturbance LVDT.

Thresholds are chosen from measured healthy spreads (``python bench/detectors.py``,
docs/safety.md): no trip over the robustness study's plants and laws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, NamedTuple

from librt.vecs import vec
from mypy_extensions import i64, mypyc_attr

from .params import RigParams
from .records import SampleRecord
from .schema import param, validate_fields
from .valve import finite as _finite
from .valve import flow_gain

ACTIONS = ("indicate", "hold", "stop")
DETECTORS = ("following_error", "force_consistency", "force_noise", "pressure_flow",
             "disturbance_consistency")


@dataclass(frozen=True)
class DetectorParams:
    following_band: float = param(6000.0, "N", "the force loop's error |r - F| beyond this ...",
                                  0.0, 1e7)
    following_time: float = param(0.25, "s", "... for this long trips following_error "
                                  "(0: not checked)", 0.0, 3600.0)
    following_action: str = param("indicate", "", "what a following-error trip does",
                                  choices=ACTIONS)
    consistency_band: float = param(1500.0, "N", "the load cell against k_f (x + x_ex) "
                                    "beyond this ...", 0.0, 1e7)
    consistency_time: float = param(0.02, "s", "... for this long trips force_consistency "
                                    "(0: not checked)", 0.0, 3600.0)
    consistency_memory: float = param(5.0, "s", "memory of the on-line estimate of the "
                                      "specimen's stiffness and the load cell's zero", 0.01, 1e5)
    consistency_action: str = param("indicate", "", "what a consistency trip does",
                                    choices=ACTIONS)
    noise_band: float = param(250.0, "N", "RMS of the residual's sample-to-sample change "
                              "beyond this trips force_noise (0: not checked)", 0.0, 1e7)
    noise_window: float = param(0.05, "s", "the RMS's window (exponential)", 0.001, 3600.0)
    noise_action: str = param("indicate", "", "what a noise trip does", choices=ACTIONS)
    flow_band: float = param(0.5, "", "the pressure equation's flow residual as a fraction of "
                             "the valve's modelled flow beyond this ...", 0.0, 1e3)
    flow_time: float = param(0.05, "s", "... for this long trips pressure_flow (0: not "
                             "checked)", 0.0, 3600.0)
    flow_window: float = param(0.1, "s", "the window the flows are integrated over",
                               0.002, 10.0)
    flow_memory: float = param(5.0, "s", "memory of the on-line estimate of the valve's gain "
                               "factor and the oil's compliance", 0.01, 1e5)
    flow_floor: float = param(0.02, "", "flow below which the valve counts as shut, as a "
                              "fraction of the rated flow (the residual's denominator's floor)",
                              1e-6, 1.0)
    flow_action: str = param("indicate", "", "what a pressure-flow trip does", choices=ACTIONS)
    accel_band: float = param(2.0e-4, "m", "the disturbance LVDT's second difference against "
                              "its accelerometer's beyond this trips disturbance_consistency "
                              "(0: not checked)", 0.0, 1.0)
    accel_window: float = param(0.05, "s", "half-span of the second difference", 0.002, 10.0)
    accel_action: str = param("indicate", "", "what a disturbance-consistency trip does",
                              choices=ACTIONS)

    def __post_init__(self) -> None:
        validate_fields(self)


@mypyc_attr(free_list_len=1, acyclic=True)  # one made and one freed a sample: reuse its memory
class Sensed(SampleRecord):
    """What the rig's controller reads at a sample (SI units): the force reference, the load
    cell, the load LVDT, P_L, the chamber pressures (NaN without their transducers), the
    disturbance LVDT and accelerometer."""

    _fields = ('reference', 'force', 'position', 'pressure', 'pressure_a', 'pressure_b',
              'dist_position', 'dist_acceleration')

    def __init__(self, reference: float, force: float, position: float, pressure: float,
                 pressure_a: float, pressure_b: float, dist_position: float,
                 dist_acceleration: float) -> None:
        self.reference = reference
        self.force = force
        self.position = position
        self.pressure = pressure
        self.pressure_a = pressure_a
        self.pressure_b = pressure_b
        self.dist_position = dist_position
        self.dist_acceleration = dist_acceleration


class Trip(NamedTuple):
    """A detector's trip: its name, the statistic and the band it crossed, its action."""

    source: str
    value: float
    limit: float
    action: str


NO_TRIPS: Final[tuple[Trip, ...]] = ()  # a sample's trips when there are none (nothing made)


def _samples(seconds: float, dt: float) -> int:
    return max(1, round(seconds / dt)) if seconds > 0.0 else 0


class _Ring:
    """The last ``n`` values; a push returns the one it displaces."""

    def __init__(self, n: int, fill: float = 0.0):
        self.buf = vec[float]([fill] * n)
        self.n: i64 = n  # i64: C integers compiled, where an int is a tagged Python int
        self.i: i64 = 0

    def push(self, x: float) -> float:
        """Store ``x`` and return the value it displaced (the one ``n`` pushes ago)."""
        i = self.i
        old = self.buf[i]
        self.buf[i] = x
        i += 1
        if i >= self.n:  # (i + 1) % n without a division: eight rings a sample (a statement:
            i = 0        # `i if i < n else 0` joins i64 with an int literal, a boxed object)
        self.i = i
        return old


class _Sustained:
    """The largest value a statistic kept for ``n`` samples running: the max over time of
    the min over the last ``n`` (a monotonic queue, in two fixed rings: no object per
    sample), the band a band-for-time check would have needed not to trip."""

    def __init__(self, n: int):
        self.n: i64 = max(1, n)
        self.cap: i64 = self.n + 1  # the queue holds at most n + 1 entries, for one push
        self.idx = vec[i64]([0] * self.cap)
        self.val = vec[float]([0.0] * self.cap)
        self.head: i64 = 0
        self.size: i64 = 0
        self.i: i64 = 0
        self.peak = 0.0

    def push(self, x: float) -> None:
        # indices modulo cap by one conditional subtraction (head, size < cap): no division
        cap, val, idx = self.cap, self.val, self.idx
        head, size = self.head, self.size
        while size:
            last = head + size - 1
            if val[last - cap if last >= cap else last] < x:
                break
            size -= 1
        tail = head + size
        if tail >= cap:
            tail -= cap
        idx[tail] = self.i
        val[tail] = x
        size += 1
        if idx[head] <= self.i - self.n:
            head += 1
            if head >= cap:
                head = 0
            size -= 1
        self.head, self.size = head, size
        self.i += 1
        if self.i >= self.n and val[head] > self.peak:
            self.peak = val[head]


class ErrorDetectors:
    """The detectors of one rig, stepped once a sample with :meth:`step`."""

    def __init__(self, params: DetectorParams, design: RigParams):
        self.p = p = params
        self._out: list[Trip] = []  # step()'s trips as they are found (emptied each sample)
        # the bands and actions step() reads each sample, as plain attributes (compiled: C
        # fields, where the parameter dataclass's are Python lookups)
        self._p_accel_action = p.accel_action
        self._p_accel_band = p.accel_band
        self._p_consistency_action = p.consistency_action
        self._p_consistency_band = p.consistency_band
        self._p_flow_action = p.flow_action
        self._p_flow_band = p.flow_band
        self._p_following_action = p.following_action
        self._p_following_band = p.following_band
        self._p_noise_action = p.noise_action
        self._p_noise_band = p.noise_band
        dt = design.integration.sample_time
        self.dt = dt
        cyl, valve = design.load_cylinder, design.valve
        self.kf_nominal = design.sensor_stiffness
        self.area = cyl.piston_area
        self.compliance = cyl.total_volume / (4.0 * cyl.bulk_modulus)
        self.leakage = cyl.leakage_coefficient
        self.ps = cyl.supply_pressure
        self.kq = flow_gain(valve)
        wn = 2.0 * math.pi * valve.spool_natural_frequency
        self.wn2, self.zw = wn * wn, 2.0 * valve.spool_damping_ratio * wn
        self.spool_substeps: i64 = max(1, math.ceil(wn * dt / 0.05))
        self.spool = self.spool_rate = 0.0
        # following error (the counts and indices are i64, as in _Ring)
        self.n_follow: i64 = _samples(p.following_time, dt)
        self.c_follow: i64 = 0
        # force consistency: exponentially weighted least squares of F on d = x + x_ex
        self.n_cons: i64 = _samples(p.consistency_time, dt)
        self.c_cons: i64 = 0
        self.mem = max(1.0, p.consistency_memory / dt)
        self.w = self.sd = self.sdd = self.sf = self.sdf = 0.0
        self.last_r = 0.0  # the residual at the last sample (N), from the second sample on
        self.noise_ms = 0.0
        self.noise_alpha = min(1.0, dt / p.noise_window)
        self.noise_warmup: i64 = 2 * round(1.0 / self.noise_alpha)  # samples before it is checked
        self.noisy = False
        # pressure flow: window sums
        self.n_win: i64 = max(2, round(p.flow_window / dt))
        self.q_ring = _Ring(self.n_win)
        self.qabs_ring = _Ring(self.n_win)
        self.p_ring = _Ring(self.n_win)
        self.x_hist = _Ring(self.n_win)
        self.pl_hist = _Ring(self.n_win)
        self.q_sum = self.qabs_sum = self.p_sum = 0.0
        self.floor = p.flow_floor * valve.rated_flow * float(self.n_win) * dt
        f = self.floor  # the ridges the least squares are drawn to the design values by
        self._ridge_g, self._ridge_c = 10.0 * f * f, 10.0 * (f / self.compliance) ** 2
        self.n_flow: i64 = _samples(p.flow_time, dt)
        self.c_flow: i64 = 0
        self.flow_mem = max(1.0, p.flow_memory / dt)
        self.flow_warmup = max(1.0, min(0.2 / dt, self.flow_mem))  # 0.2 s of learning first
        self.f_w = self.f_qq = self.f_qp = self.f_pp = self.f_qy = self.f_py = 0.0
        # disturbance: box * box of the acceleration against the LVDT's second difference
        self.n_acc: i64 = max(1, round(p.accel_window / dt))
        self.a_ring = _Ring(self.n_acc)
        self.b1_ring = _Ring(self.n_acc)
        self.xd_ring = _Ring(2 * self.n_acc)
        self.b1 = self.b2 = 0.0
        self.acc_bad = False
        self.k: i64 = 0
        self.prev: Sensed | None = None
        # the largest value of each statistic once checked (how close a run came to its band;
        # for the band-for-time checks, the largest value kept for their time)
        self._noise_peak = self._acc_peak = 0.0
        self._follow_peak = _Sustained(self.n_follow)
        self._cons_peak = _Sustained(self.n_cons)
        self._flow_peak = _Sustained(self.n_flow)

    @property
    def peaks(self) -> dict[str, float]:
        """Each detector's largest statistic so far, in DETECTORS' order."""
        return {"following_error": self._follow_peak.peak,
                "force_consistency": self._cons_peak.peak, "force_noise": self._noise_peak,
                "pressure_flow": self._flow_peak.peak,
                "disturbance_consistency": self._acc_peak}

    def step(self, s: Sensed, valve: float) -> tuple[Trip, ...]:
        """The trips of this sample (NO_TRIPS, made once, when there are none): ``s`` what is
        read now, ``valve`` the voltage the valve was given over the interval that led here
        (V)."""
        out = self._out
        if len(out):  # (a step that raised)
            out.clear()
        if not (_finite(s.dist_position) and _finite(s.dist_acceleration)):
            # the disturbance LVDT or accelerometer reads nothing: inconsistent beyond any
            # band; nothing is learnt from the sample
            if self._p_accel_band > 0.0 and not self.acc_bad:
                out.append(Trip("disturbance_consistency", math.inf, self._p_accel_band,
                                self._p_accel_action))
            self.acc_bad = True
            return self._found()
        if not (_finite(s.reference) and _finite(s.force) and _finite(s.position)
                and _finite(s.pressure)):
            return self._found()
        prev = self.prev
        self.prev = s
        self.k += 1
        # -- following error
        if self.n_follow:
            e = s.reference - s.force
            self._follow_peak.push(abs(e))
            if abs(e) > self._p_following_band:
                self.c_follow += 1
                if self.c_follow == self.n_follow:
                    out.append(Trip("following_error", e, self._p_following_band, self._p_following_action))
            else:
                self.c_follow = 0
        # -- load cell against the LVDTs
        d = s.position + s.dist_position
        if self.w > 0.0:
            md, mf = self.sd / self.w, self.sf / self.w
            var = self.sdd / self.w - md * md
            cov = self.sdf / self.w - md * mf
            # the stiffness estimate needs excitation: a tenth of the band's displacement
            lim = 0.1 * self._p_consistency_band / self.kf_nominal
            k = cov / var if var > lim * lim else self.kf_nominal
            r = s.force - mf - k * (d - md)
        else:
            r = 0.0
        inside = abs(r) <= self._p_consistency_band
        if self.n_cons and self.w >= 100.0:
            self._cons_peak.push(abs(r))
            if not inside:
                self.c_cons += 1
                if self.c_cons == self.n_cons:
                    out.append(Trip("force_consistency", r, self._p_consistency_band,
                                    self._p_consistency_action))
            else:
                self.c_cons = 0
        if inside or float(self.c_cons) > float(self.n_cons) + self.mem or self.w < 100.0:
            # learn while consistent; a lasting disagreement (beyond the memory) is the rig's
            # new state, and the first 100 samples set the estimate up
            a = 1.0 if self.w + 1.0 < self.mem else 1.0 - 1.0 / self.mem  # a growing window first
            self.w = a * self.w + 1.0
            self.sd = a * self.sd + d
            self.sdd = a * self.sdd + d * d
            self.sf = a * self.sf + s.force
            self.sdf = a * self.sdf + d * s.force
        if self._p_noise_band > 0.0 and self.k > 1:  # a residual from the sample before
            dr = r - self.last_r
            self.noise_ms += self.noise_alpha * (dr * dr - self.noise_ms)
            rms = math.sqrt(self.noise_ms)
            if self.k > self.noise_warmup and rms > self._noise_peak:
                self._noise_peak = rms
            if rms > self._p_noise_band:
                if not self.noisy and self.k > self.noise_warmup:
                    out.append(Trip("force_noise", rms, self._p_noise_band, self._p_noise_action))
                self.noisy = True
            elif rms < 0.8 * self._p_noise_band:
                self.noisy = False
        self.last_r = r
        # -- the pressure equation over a window
        if prev is not None:
            q = self._valve_flow(valve, prev)
            dt = self.dt
            self.q_sum += q * dt - self.q_ring.push(q * dt)
            self.qabs_sum += abs(q) * dt - self.qabs_ring.push(abs(q) * dt)
            self.p_sum += prev.pressure * dt - self.p_ring.push(prev.pressure * dt)
            x_old = self.x_hist.push(s.position)
            pl_old = self.pl_hist.push(s.pressure)
            if self.n_flow and self.k > self.n_win + 1:
                self._flow_check(s.position - x_old, s.pressure - pl_old, out)
        else:
            self.x_hist.buf = vec[float]([s.position] * self.x_hist.n)
            self.pl_hist.buf = vec[float]([s.pressure] * self.pl_hist.n)
        # -- the disturbance LVDT against its accelerometer
        if self._p_accel_band > 0.0:
            n = self.n_acc
            a = s.dist_acceleration
            self.b1 += a - self.a_ring.push(a)
            b1_old = self.b1_ring.push(self.b1)
            b2_prev = self.b2
            self.b2 += self.b1 - b1_old
            x_old = self.xd_ring.push(s.dist_position)  # x(k - 2n)
            if self.k > 3 * n + 1:
                x_mid = self.xd_ring.buf[(self.xd_ring.i + n - 1) % (2 * n)]  # x(k - n)
                second = s.dist_position - 2.0 * x_mid + x_old
                err = second - b2_prev * self.dt * self.dt
                if abs(err) > self._acc_peak:
                    self._acc_peak = abs(err)
                if abs(err) > self._p_accel_band:
                    if not self.acc_bad:
                        out.append(Trip("disturbance_consistency", err, self._p_accel_band,
                                        self._p_accel_action))
                    self.acc_bad = True
                else:
                    self.acc_bad = False
        return self._found()

    def _found(self) -> tuple[Trip, ...]:
        """The trips step() found, its scratch list emptied for the next sample."""
        out = self._out
        if not len(out):
            return NO_TRIPS
        found = tuple(out)
        out.clear()
        return found

    def _flow_check(self, dx: float, dp: float, out: list[Trip]) -> None:
        """The window's continuity: the valve's flow volume g Q (Q the design valve's, g its
        gain factor) against A dx + c dP + C_t int P dt (c = V_t/(4 beta_e)), g and c
        estimated on line (least squares over ``flow_memory``, drawn to the design values
        by a weak prior) so that a rig with more air in its oil or a worn valve is no
        fault, while a sudden change of what the valve passes is."""
        qw = self.q_sum
        y = self.area * dx + self.leakage * self.p_sum
        f = self.floor
        ridge_g, ridge_c = self._ridge_g, self._ridge_c
        a11, a12, a22 = self.f_qq + ridge_g, -self.f_qp, self.f_pp + ridge_c
        b1, b2 = self.f_qy + ridge_g, -self.f_py + ridge_c * self.compliance
        det = a11 * a22 - a12 * a12
        g, c = ((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det) if det > 0.0 else (
            1.0, self.compliance)
        rel = (g * qw - c * dp - y) / (abs(g) * self.qabs_sum + f)
        inside = abs(rel) <= self._p_flow_band
        if self.f_w >= self.flow_warmup:
            self._flow_peak.push(abs(rel))
            if not inside:
                self.c_flow += 1
                if self.c_flow == self.n_flow:
                    out.append(Trip("pressure_flow", rel, self._p_flow_band, self._p_flow_action))
            else:
                self.c_flow = 0
        lasting = float(self.c_flow) > float(self.n_flow) + self.flow_mem
        if inside or lasting or self.f_w < self.flow_warmup:
            a = 1.0 if self.f_w + 1.0 < self.flow_mem else 1.0 - 1.0 / self.flow_mem
            self.f_w = a * self.f_w + 1.0
            self.f_qq = a * self.f_qq + qw * qw
            self.f_qp = a * self.f_qp + qw * dp
            self.f_pp = a * self.f_pp + dp * dp
            self.f_qy = a * self.f_qy + qw * y
            self.f_py = a * self.f_py + dp * y

    def _valve_flow(self, u: float, prev: Sensed) -> float:
        """The design valve's load flow over the last interval for voltage ``u`` (m^3/s):
        its spool (second order) advanced, the drops from the chamber pressures when read."""
        h = self.dt / float(self.spool_substeps)
        s, sd = self.spool, self.spool_rate
        for _step in range(self.spool_substeps):  # semi-implicit Euler, wn h <= 0.05
            sd += h * (self.wn2 * (u - s) - self.zw * sd)
            s += h * sd
        self.spool, self.spool_rate = s, sd
        ps = self.ps
        pa, pb = prev.pressure_a, prev.pressure_b
        if pa == pa and pb == pb:  # both chambers: each side's drop (tank at 0)
            if s >= 0.0:
                drop_a, drop_b = ps - pa, pb
            else:
                drop_a, drop_b = pa, ps - pb
            root = (_sroot(drop_a) + _sroot(drop_b)) / math.sqrt(2.0)
        else:
            root = _sroot(ps - prev.pressure if s >= 0.0 else ps + prev.pressure)
        return self.kq * s * root



def _sroot(x: float) -> float:
    return math.sqrt(x) if x >= 0.0 else -math.sqrt(-x)
