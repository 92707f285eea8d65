"""Integration kernels of the servo model (:mod:`foreco.robot.servo`) and of the arm error
(:mod:`foreco.robot.arm`), and the value checks both modules share.

One recursion, written with the same floating-point operations in the same order everywhere,
so that every form agrees bit for bit (tests check it): :func:`_numpy_kernel`, vectorised
across joints (a Python loop over internal steps); :func:`_joint_period`, one joint over one
period in scalar code, which :func:`_scalar_kernel` (a whole stream) calls; and
:func:`_joints_period`, every joint over one period with the joints interleaved inside each
step, which :func:`_arm_windows` (only the slots where a run leaves its reference) calls. The
scalar functions run as plain Python or, compiled lazily by numba (``import foreco`` never
imports numba), as machine code; the compiled drivers call compiled, inlined copies of the
period functions (see :func:`_compiled`).

Per internal step ``h`` and joint::

    e = r - q;  u = kp e + ki I + kd (rd - v);  a = clip(u, +-amax);  vt = a h + v
    vn = clip(vt, +-vmax);  I += 0 if (conditional and (a != u or vn != vt) and e a > 0) else e h
    I = clip(I, +-ilim);  v = vn;  q += v h
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.jit import rebind

ENGINES = ("auto", "numba", "numpy")


# ---------------------------------------------------------------------- value checks
def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    return repr(value)


def _bounds(positive: bool | None, allow_inf: bool) -> str:
    kind = "number" if allow_inf else "finite number"
    return kind if positive is None else f"{kind} {'> 0' if positive else '>= 0'}"


def _number(value: Any, name: str, *, positive: bool | None = True,
            allow_inf: bool = False) -> float:
    """``value`` as a float (> 0, >= 0 or any sign), or a ConfigError naming the field."""
    message = f"'{name}' must be a {_bounds(positive, allow_inf)}, got {_show(value)}"
    if isinstance(value, bool):
        raise ConfigError(message)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(message) from None
    if math.isnan(number) or (math.isinf(number) and not allow_inf) or (
            positive is not None and (number < 0 or (positive and number == 0))):
        raise ConfigError(message)
    return number


def command_rate(command: np.ndarray, previous: np.ndarray, period_s: float,
                 max_velocity: np.ndarray, feedforward: bool) -> np.ndarray:
    """Desired velocity of the D term: the slope between successive commands, clipped to
    ``+-max_velocity``; zeros without velocity feed-forward. Shapes (n, d) -> (n, d)."""
    if not feedforward:
        return np.zeros(command.shape)
    return np.maximum(np.minimum((command - previous) / period_s, max_velocity), -max_velocity)


# ---------------------------------------------------------------------- the recursion
def _numpy_kernel(setpoints, rates, substeps, h, kp, ki, kd, amax, vmax,  # noqa: ANN001
                  ilim, conditional, q, v, integ, out_q, out_v, out_i) -> None:
    """Every row of ``setpoints`` for ``substeps`` steps; rows of the state into ``out_*``
    (``out_i`` may have 0 rows: integrals not recorded)."""
    neg_amax, neg_vmax, neg_ilim = -amax, -vmax, -ilim
    e, u, a, vt, tmp = (np.empty_like(q) for _ in range(5))
    vn = np.empty_like(q)
    sat = np.empty(q.shape, dtype=bool)
    push = np.empty(q.shape, dtype=bool)
    record_i = out_i.shape[0] > 0
    for k in range(setpoints.shape[0]):
        r = setpoints[k]
        rd = rates[k]
        for _ in range(substeps):
            np.subtract(r, q, out=e)
            np.multiply(kp, e, out=u)
            np.multiply(ki, integ, out=tmp)
            u += tmp
            np.subtract(rd, v, out=tmp)
            tmp *= kd
            u += tmp
            np.minimum(u, amax, out=a)
            np.maximum(a, neg_amax, out=a)
            np.multiply(a, h, out=vt)
            vt += v
            np.minimum(vt, vmax, out=vn)
            np.maximum(vn, neg_vmax, out=vn)
            np.multiply(e, h, out=tmp)
            if conditional:
                # the actuator saturates (demand or velocity clipped) and the error pushes on
                np.not_equal(a, u, out=sat)
                np.not_equal(vn, vt, out=push)
                sat |= push
                np.multiply(e, a, out=u)
                np.greater(u, 0.0, out=push)
                sat &= push
                np.copyto(tmp, 0.0, where=sat)
            integ += tmp
            np.minimum(integ, ilim, out=integ)
            np.maximum(integ, neg_ilim, out=integ)
            v[:] = vn
            np.multiply(v, h, out=tmp)
            q += tmp
        out_q[k] = q
        out_v[k] = v
        if record_i:
            out_i[k] = integ


def _joint_period(r, rd, substeps, h, kp, ki, kd, amax, vmax, ilim,  # noqa: ANN001
                  conditional, q, v, i):
    """One joint held at set-point ``r`` (desired velocity ``rd``) for ``substeps`` steps;
    returns its new ``(q, v, I)``. The scalar form of :func:`_numpy_kernel`'s step."""
    for _ in range(substeps):
        e = r - q
        u = kp * e
        u += ki * i
        u += (rd - v) * kd
        a = max(min(u, amax), -amax)
        vt = a * h
        vt += v
        vn = max(min(vt, vmax), -vmax)
        de = e * h
        if conditional and (a != u or vn != vt) and e * a > 0.0:
            de = 0.0
        i += de
        i = max(min(i, ilim), -ilim)
        v = vn
        q += v * h
    return q, v, i


def _joints_period(r, rd, substeps, h, kp, ki, kd, amax, vmax, ilim,  # noqa: ANN001
                   conditional, q, v, integ) -> None:
    """Every joint held at set-points ``r`` (desired velocities ``rd``, shape (d,)) for
    ``substeps`` steps, updating ``q``, ``v``, ``integ`` in place: :func:`_joint_period`'s
    operations joint by joint inside each step, so that the joints' independent chains
    overlap in the CPU (compiled, about 1.7 times faster than one joint after the other)."""
    d = q.shape[0]
    for _ in range(substeps):
        for j in range(d):
            qj = q[j]
            vj = v[j]
            ij = integ[j]
            e = r[j] - qj
            u = kp[j] * e
            u += ki[j] * ij
            u += (rd[j] - vj) * kd[j]
            a = max(min(u, amax[j]), -amax[j])
            vt = a * h
            vt += vj
            vn = max(min(vt, vmax[j]), -vmax[j])
            de = e * h
            if conditional and (a != u or vn != vt) and e * a > 0.0:
                de = 0.0
            ij += de
            integ[j] = max(min(ij, ilim[j]), -ilim[j])
            v[j] = vn
            q[j] = qj + vn * h


def _scalar_kernel(setpoints, rates, substeps, h, kp, ki, kd, amax, vmax,  # noqa: ANN001
                   ilim, conditional, q, v, integ, out_q, out_v, out_i) -> None:
    """:func:`_numpy_kernel` in scalar code, joint by joint (the numba engine)."""
    n, d = setpoints.shape
    record_i = out_i.shape[0] > 0
    for j in range(d):
        qj, vj, ij = q[j], v[j], integ[j]
        for k in range(n):
            qj, vj, ij = _joint_period(setpoints[k, j], rates[k, j], substeps, h, kp[j], ki[j],
                                       kd[j], amax[j], vmax[j], ilim[j], conditional, qj, vj, ij)
            out_q[k, j] = qj
            out_v[k, j] = vj
            if record_i:
                out_i[k, j] = ij
        q[j], v[j], integ[j] = qj, vj, ij


# ---------------------------------------------------------------------- the arm's windows
def _arm_windows(sent, executed, offset, initial, ref_q, ref_v, ref_i,  # noqa: ANN001, C901
                 ref_acc, ref_cmd_acc, substeps, h, period, kp, ki, kd, amax, vmax, ilim,
                 conditional, feedforward, tol, out_idx, out_q):
    """Integrate the servo only where ``executed`` leaves the reference (``sent``).

    ``executed`` (n, d) are slots ``offset .. offset + n - 1`` of the reference stream ``sent``
    (T, d); outside them the executed commands are the sent ones, and before slot 0 the arm
    rests at ``initial`` with that set-point. A window opens at the first slot whose command
    differs, from the reference state at the slot before (``ref_*[g - 1]``; rest at slot 0),
    and closes after a slot ``g`` whose command and previous command equal the sent ones and
    whose state ``(q, v, I)`` is within ``tol`` of ``ref_*[g]`` on every joint (from there on
    the servo sees the reference's inputs from the reference's state: it is the reference).

    Writes the window slots' global indices into ``out_idx`` and their positions into
    ``out_q``; returns ``(n_window_slots, peak arm acceleration, peak command acceleration,
    n_windows)``, both accelerations over the ``n`` slots (rad/s^2): the arm's as
    ``max |v_g - v_{g-1}| / period`` (``v_{-1} = 0``), the commands' as
    ``max |(c_g - c_{g-1}) - (c_{g-1} - c_{g-2})| / period**2`` (``c_{-1} = c_{-2} =
    initial``), both the reference's precomputed values (``ref_acc``, ``ref_cmd_acc``) where
    nothing differs.
    """
    n, d = executed.shape
    q = np.empty(d)
    v = np.empty(d)
    integ = np.empty(d)
    vprev = np.empty(d)
    rd = np.zeros(d)
    p2 = period * period
    in_window = False
    eq1 = True                  # the command of slot g - 1 is the sent one
    eq2 = True                  # ... of slot g - 2
    n_out = 0
    n_windows = 0
    arm_acc = 0.0
    cmd_acc = 0.0
    for k in range(n):
        g = offset + k
        eq = True
        for j in range(d):
            if executed[k, j] != sent[g, j]:
                eq = False
                break
        if eq and eq1 and eq2:
            ca = ref_cmd_acc[g]
        else:
            ca = 0.0
            for j in range(d):
                c0 = executed[k, j]
                c1 = executed[k - 1, j] if k >= 1 else (sent[g - 1, j] if g >= 1 else initial[j])
                c2 = executed[k - 2, j] if k >= 2 else (sent[g - 2, j] if g >= 2 else initial[j])
                x = abs((c0 - c1) - (c1 - c2)) / p2
                if x > ca:
                    ca = x
        if ca > cmd_acc:
            cmd_acc = ca
        if not in_window and not eq:
            in_window = True
            n_windows += 1
            for j in range(d):
                if g == 0:
                    q[j], v[j], integ[j] = initial[j], 0.0, 0.0
                else:
                    q[j], v[j], integ[j] = ref_q[g - 1, j], ref_v[g - 1, j], ref_i[g - 1, j]
                vprev[j] = v[j]
        if in_window:
            acc = 0.0
            close = eq and eq1
            if feedforward:
                for j in range(d):
                    c0 = executed[k, j]
                    c1 = executed[k - 1, j] if k >= 1 else (sent[g - 1, j] if g >= 1
                                                            else initial[j])
                    rd[j] = max(min((c0 - c1) / period, vmax[j]), -vmax[j])
            _joints_period(executed[k], rd, substeps, h, kp, ki, kd, amax, vmax, ilim,
                           conditional, q, v, integ)
            for j in range(d):
                qj, vj, ij = q[j], v[j], integ[j]
                x = abs(vj - vprev[j]) / period
                if x > acc:
                    acc = x
                vprev[j] = vj
                out_q[n_out, j] = qj
                if close and (abs(qj - ref_q[g, j]) > tol or abs(vj - ref_v[g, j]) > tol
                              or abs(ij - ref_i[g, j]) > tol):
                    close = False
            out_idx[n_out] = g
            n_out += 1
            if acc > arm_acc:
                arm_acc = acc
            if close:
                in_window = False
        elif ref_acc[g] > arm_acc:
            arm_acc = ref_acc[g]
        eq2 = eq1
        eq1 = eq
    return n_out, arm_acc, cmd_acc, n_windows


# ---------------------------------------------------------------------- engines
_COMPILED: dict[str, Any] = {}


def _compiled(name: str) -> Any:
    """The numba-compiled ``"servo"`` (:func:`_scalar_kernel`, calling a compiled, inlined
    :func:`_joint_period`) or ``"arm"`` (:func:`_arm_windows`, calling a compiled, inlined
    :func:`_joints_period`) driver; compiled on first use (or loaded from numba's cache)."""
    if not _COMPILED:
        import numba  # lazy: `import foreco` must not import numba

        jit = numba.njit(cache=True, nogil=True)
        inline = numba.njit(cache=True, nogil=True, inline="always")
        _COMPILED["servo"] = jit(rebind(_scalar_kernel, _joint_period=inline(_joint_period)))
        _COMPILED["arm"] = jit(rebind(_arm_windows, _joints_period=inline(_joints_period)))
    return _COMPILED[name]


def has_numba() -> bool:
    """Whether numba is installed (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def resolve_engine(engine: Any, fallback: str = "numpy") -> str:
    """``"numba"`` or ``fallback`` for ``engine`` in ``("auto", "numba", fallback)``."""
    allowed = ("auto", "numba", fallback)
    if engine not in allowed:
        raise ConfigError(f"'engine' must be one of {allowed}, got {_show(engine)}")
    if engine == "auto":
        return "numba" if has_numba() else fallback
    if engine == "numba" and not has_numba():
        raise ConfigError("'engine' is 'numba' but numba is not installed (pip install numba)")
    return str(engine)


def servo_kernel(engine: str) -> Any:
    """The whole-stream kernel of a resolved engine (``"numba"``, ``"numpy"`` or
    ``"python"``: the scalar code uncompiled)."""
    if engine == "numba":
        return _compiled("servo")
    return _numpy_kernel if engine == "numpy" else _scalar_kernel


def arm_kernel(engine: str) -> Any:
    """:func:`_arm_windows`, compiled (``"numba"``) or as plain Python (``"python"``)."""
    return _compiled("arm") if engine == "numba" else _arm_windows
