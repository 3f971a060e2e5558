"""Symbolic derivation of the wing model (eq. 1-9) with sympy, and code generation.

The paper derived T, d, Q_k and Q_aero in Maple; here sympy does it. :func:`derive` builds the
expressions; :func:`generate` writes ``_generated.py``: straight-line numeric functions (common
subexpressions eliminated) that take scalars or numpy arrays (batches broadcast) and compile
unchanged with numba. Regenerate with ``python -m batwing_sim.derivation`` (a test checks that
the committed file is what this module generates).

Conventions (MODEL.md): base frame b with x the flapping axis, y along the outstretched wing,
z up at q1 = 0; the wing frame w = R_x(q1) b; every link lies along its local y axis; q2, q3, q4
rotate about the (parallel) local z axes, so the linkage is planar in the wing's x-y plane.
"""

from __future__ import annotations

import os
from typing import Any

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from batwing_sim import outputs as ov
from batwing_sim.params import VECTOR_FIELDS

GENERATED_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), '_generated.py')

q = sp.symbols('q1:5', real=True)
qd = sp.symbols('qd1:5', real=True)
s_sign = sp.Symbol('s', real=True)            # sign(qd1) used by eq. 9 (fixed per RK4 substep)
P = {name: sp.Symbol(name, real=True) for name in VECTOR_FIELDS}


def Rx(a: Any) -> sp.Matrix:
    """Rotation about x (eq. 2)."""
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def Rz(a: Any) -> sp.Matrix:
    """Rotation about z (eq. 2)."""
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def kinematics() -> dict[str, Any]:
    """Eq. 2: link rotations, COM positions (base frame), body angular velocities, hand tip."""
    la, lf, lh = P['l_a'], P['l_f'], P['l_h']
    R_a = Rx(q[0]) * Rz(q[1])
    R_f = R_a * Rz(q[2])
    R_h = R_f * Rz(q[3])
    o_f = R_a * sp.Matrix([0, la, 0])
    o_h = o_f + R_f * sp.Matrix([0, lf, 0])
    rc = [R_a * sp.Matrix([0, la / 2, 0]), o_f + R_f * sp.Matrix([0, lf / 2, 0]),
          o_h + R_h * sp.Matrix([0, lh / 2, 0])]
    tip = o_h + R_h * sp.Matrix([0, lh, 0])
    w_a = Rz(q[1]).T * sp.Matrix([qd[0], 0, 0]) + sp.Matrix([0, 0, qd[1]])
    w_f = Rz(q[2]).T * w_a + sp.Matrix([0, 0, qd[2]])
    w_h = Rz(q[3]).T * w_f + sp.Matrix([0, 0, qd[3]])
    # hand tip in the wing frame (eq. 6: r_tw)
    r_tw = Rz(q[1]) * (sp.Matrix([0, la, 0]) + Rz(q[2]) * (
        sp.Matrix([0, lf, 0]) + Rz(q[3]) * sp.Matrix([0, lh, 0])))
    return {'R': [R_a, R_f, R_h], 'rc': rc, 'omega': [w_a, w_f, w_h], 'tip': tip,
            'r_tw': r_tw}


def aero_closed_forms() -> dict[str, Any]:
    """Eq. 7 integrated over the half span (with y^2 qd1^2 as the blade speed), eq. 8's role.

    Returns the spanwise integrals without the force coefficient: F = int (y^2 w^2 + v^2) c_y/2,
    Mx = int y (...), My = int (x_lr + y tanL - c_y/4)(...); and the printed eq. 8 ratios.
    """
    y, b, w, t = sp.symbols('y b w tanL', real=True)
    cr, ct, xlr, v = P['cr'], P['ct'], P['xlr'], P['vinf']
    eta = ct / cr
    c_y = cr * (1 - 2 * y * (1 - eta) / b)
    dq = (y ** 2 * w ** 2 + v ** 2) * c_y / 2
    F = sp.integrate(dq, (y, 0, b / 2))
    Mx = sp.integrate(y * dq, (y, 0, b / 2))
    My = sp.integrate((xlr + y * t - c_y / 4) * dq, (y, 0, b / 2))
    return {'y': y, 'b': b, 'w': w, 'tanL': t, 'F': sp.factor(F), 'Mx': Mx, 'My': My}


def derive() -> dict[str, Any]:
    """All expressions the generated code evaluates."""
    kin = kinematics()
    qv, qdv = sp.Matrix(q), sp.Matrix(qd)
    m = [P['m_a'], P['m_f'], P['m_h']]
    inertia = [sp.diag(P['Iax'], P['Iay'], P['Iaz']), sp.diag(P['Ifx'], P['Ify'], P['Ifz']),
               sp.diag(P['Ihx'], P['Ihy'], P['Ihz'])]
    g, alpha = P['g'], P['alpha']
    # --- TMT (eq. 4): x_COM = [rc_a rc_f rc_h | omega rows], T = d x / d q
    x_pos = sp.Matrix.vstack(*kin['rc'])
    omega = sp.Matrix.vstack(*kin['omega'])
    T_pos = x_pos.jacobian(qv)
    T_rot = omega.jacobian(qdv)                       # omega = T_rot(q) qd
    T = sp.Matrix.vstack(T_pos, T_rot)
    gconv = (T * qdv).jacobian(qv) * qdv             # convective acceleration: xdd = T qdd + g
    Mdiag = []
    for i in range(3):
        Mdiag += [m[i]] * 3
    Mbig = sp.diag(*Mdiag, *inertia)
    f_g = []
    for i in range(3):
        f_g += [-g * m[i] * sp.sin(alpha), 0, -g * m[i] * sp.cos(alpha)]
    f = sp.Matrix(f_g + [0] * 9)
    gyro = []
    for i in range(3):
        wi = kin['omega'][i]
        gyro += list(P['gyro'] * wi.cross(inertia[i] * wi))
    gyro = sp.Matrix([0] * 9 + gyro)
    Mbar = T.T * Mbig * T
    h = T.T * (f - Mbig * gconv - gyro)
    # --- membrane (eq. 6, signs corrected and sweep from the geometry; MODEL.md)
    r_tw = kin['r_tw']
    J_tw = r_tw.jacobian(qv)
    cr, ct, xlr, xlt = P['cr'], P['ct'], P['xlr'], P['xlt']
    eta = ct / cr
    b = 2 * r_tw[1]
    xte = xlr - cr
    I_lam = (2 / b) * ((r_tw[0] - (ct - xlt)) * cr + eta * cr ** 2 / 2 - (xlr ** 2 - xte ** 2) / 2)
    l_k = b / 2
    tension = P['kw'] * (l_k - P['l0'])               # per metre of root chord
    Qk = sp.Matrix([-tension * (J_tw[0, j] * I_lam + J_tw[1, j] * cr) for j in range(4)])
    # --- aerodynamics (eq. 7-9)
    ac = aero_closed_forms()
    tanL = 2 * (r_tw[0] + xlt - xlr) / b              # leading-edge sweep (eq. 6: Lambda_l)
    subs = {ac['b']: b, ac['tanL']: tanL, ac['w']: qd[0]}
    F = ac['F'].subs(subs)
    X = (ac['My'] / ac['F']).subs(subs)               # m_y / f_nw: chordwise CoP
    Y = (ac['Mx'] / ac['F']).subs(subs)               # m_x / f_nw: spanwise CoP
    AR = 2 * b / (cr * (1 + eta))
    tanL25 = tanL - (1 - eta) / (AR * (1 + eta))
    cosL25 = 1 / sp.sqrt(1 + tanL25 ** 2)
    a3d = sp.pi * AR / (1 + sp.sqrt(1 + (sp.pi * AR / (P['a0'] * cosL25)) ** 2))
    CL = a3d * alpha
    CD = P['cd0'] + CL ** 2 / (sp.pi * AR * P['ew'])
    rho = P['rho']
    f_nw = rho * (CL + CD * alpha) * F                 # wing-normal force (eq. 8, first line)
    f_tw = rho * (CL * alpha - CD) * F                 # wing-tangential, + toward leading edge
    f_aero = P['aero'] * Rx(q[0]) * sp.Matrix([f_tw, 0, -f_nw * s_sign])
    rp = Rx(q[0]) * sp.Matrix([X, Y, 0])
    Qa = rp.jacobian(qv).T * f_aero
    Qd = -P['cv'] * qdv
    rhs = h + Qk + Qa + Qd
    KE = (qdv.T * Mbar * qdv)[0] / 2
    PE = sum(g * m[i] * (sp.sin(alpha) * kin['rc'][i][0] + sp.cos(alpha) * kin['rc'][i][2])
             for i in range(3))
    # --- reduced coordinate u = q2: q = [q1, u, r3 u, r3 r4 u - off4]
    u, ud, qdd1 = sp.symbols('u ud qdd1', real=True)
    r3, r4, off = P['r3'], P['r4'], P['off4']
    red = {q[1]: u, q[2]: r3 * u, q[3]: r3 * r4 * u - off,
           qd[1]: ud, qd[2]: r3 * ud, qd[3]: r3 * r4 * ud}
    n = sp.Matrix([0, 1, r3, r3 * r4])
    e1 = sp.Matrix([1, 0, 0, 0])
    num = (n.T * (rhs - Mbar * e1 * qdd1))[0]
    den = (n.T * Mbar * n)[0]
    udd = (num / den).xreplace(red)
    return {
        'kin': kin, 'T': T, 'gconv': gconv, 'omega': omega, 'Mbar': Mbar, 'h': h, 'Qk': Qk,
        'Qa': Qa, 'Qd': Qd, 'rhs': rhs, 'f_aero': f_aero, 'f_nw': f_nw, 'f_tw': f_tw, 'rp': rp,
        'r_tw': r_tw, 'J_tw': J_tw, 'KE': KE, 'PE': PE, 'udd': udd, 'reduced': (u, ud, qdd1),
        'tension': tension, 'aero': ac,
    }


_HEADER = '''"""GENERATED by batwing_sim.derivation from the sympy derivation: do not edit.

Straight-line numeric code for the wing model. Arguments are floats or numpy arrays (which
broadcast); P is the parameter vector of batwing_sim.params.VECTOR_FIELDS (P[i] may be an
array per wing). The functions compile unchanged with numba (batwing_sim.fast).
"""
# ruff: noqa
from numpy import arctan, cos, pi, sin, sqrt
'''


def _emit(name: str, args: list[str], outputs: list[Any], doc: str) -> str:
    reps, exprs = sp.cse(outputs, symbols=sp.numbered_symbols('x'), optimizations='basic')
    printer = PythonCodePrinter({'fully_qualified_modules': False,
                                                    'standard': 'python3'})
    lines = [f'def {name}({", ".join(args)}):', f'    """{doc}"""']
    for i, field in enumerate(VECTOR_FIELDS):
        lines.append(f'    {field} = P[{i}]')
    for sym, expr in reps:
        lines.append(f'    {sym} = {_fix(printer.doprint(expr))}')
    outs = ', '.join(repr(float(e)) if e.is_Number else _fix(printer.doprint(e))
                     for e in exprs)   # constants as floats: homogeneous tuples for numba
    lines.append(f'    return ({outs},)')
    return '\n'.join(lines) + '\n'


def _fix(code: str) -> str:
    return code.replace('math.', '')


def generate(path: str = GENERATED_PATH) -> str:
    """Derive and write the generated module; return its text."""
    d = derive()
    qa = [str(s) for s in q] + [str(s) for s in qd]
    mbar = [d['Mbar'][i, j] for i in range(4) for j in range(i, 4)]
    parts = [_HEADER]
    parts.append(_emit(
        'eom', qa + ['s', 'P'], mbar + list(d['h']) + list(d['Qk']) + list(d['Qa']),
        'Mbar upper triangle (10, row-major), h = T^T(f - M g - gyro) (4), Q_k (4), Q_aero (4).'))
    parts.append(_emit(
        'tmt', qa + ['P'], list(d['T']) + list(d['gconv']) + list(d['omega']),
        'T (18x4, row-major), convective acceleration g = d(T qd)/dq qd (18), omega (9).'))
    by_name = {'aero_force': list(d['f_aero']), 'f_nw': [d['f_nw']], 'f_tw': [d['f_tw']],
               'center_of_pressure': list(d['rp']), 'tip': list(d['kin']['tip']),
               'tip_wing': list(d['r_tw']), 'tension_per_chord': [d['tension']],
               'kinetic_energy': [d['KE']], 'potential_energy': [d['PE']]}
    outs: list[Any] = []
    for name, size, _ in ov.FIELDS:  # the layout's one home: batwing_sim.outputs
        if len(by_name[name]) != size:
            raise ValueError(f'output {name}: {len(by_name[name])} entries, the table has {size}')
        outs += by_name[name]
    parts.append(_emit(
        'outputs', qa + ['s', 'P'], outs,
        'f_aero (3, base), f_nw, f_tw, CoP rp (3, base), tip (3, base), r_tw (3, wing), '
        'membrane tension per metre of chord, kinetic and potential energy.'))
    u, ud, qdd1 = d['reduced']
    parts.append(_emit(
        'reduced', ['u', 'ud', 'q1', 'qd1', 'qdd1', 's', 'P'], [d['udd']],
        'Acceleration of the free coordinate u = q2 given the prescribed q1 path (1-tuple).'))
    text = '\n\n'.join(parts)
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(text)
    return text


if __name__ == '__main__':
    generate()
    print(f'wrote {GENERATED_PATH}')
