"""Named offsets into the few flat arrays the kernels pass around.

numba's compile time grows with the number of arrays a function receives (every array in a tuple
argument is unpacked and reference-counted in every function of the call chain: a chain taking a
40-array tuple compiled ~6× slower than one taking 2 arrays). So the kernels see a law as seven
arrays (:class:`~ftquad_control.compiled.law_kernel.LawData`) and use one 2-D scratch array per
thread; this module names the slots. Sizes are in the comments (a row count where the name is a
block of rows, columns in parentheses).
"""

from __future__ import annotations

# --- float parameters P of a law (LawData.params) -----------------------------------------------
MASS, IX, IY, IZ = 0, 1, 2, 3  # kg, kg·m²
KT, KR, GRAVITY, HOVER = 4, 5, 6, 7  # k_t, k_r, g, m g
K_TRANS = 8  # 4 transversal chain gains
K_TAN = 12  # 3 tangential chain gains
K_YAW = 15  # 2 yaw chain gains
YAW_REF = 17
MIN_THRUST, MIN_COS, MIN_TUBE, MIN_DET = 18, 19, 20, 21  # SingularityLimits
PERIOD, LAM_LO, LAM_HI, UNIT_SCALE = 22, 23, 24, 25  # path (period, unit_scale NaN when absent)
AXIS = 26  # 3: reference axis of a derived normal frame
ARC_OFFSET = 29
GL_NODES = 30  # 8: Gauss–Legendre rule on [−1, 1]
GL_WEIGHTS = 38  # 8
CONE_BIAS, CONE_SPIN = 46, 47  # ConingSettings: bias (N, 0 = the seed's law), full_spin (rad/s)
K_TRANS_FAULT = 48  # 4 transversal chain gains of the three-rotor laws (Gains.fault_transversal)
K_TAN_FAULT = 52  # 3 tangential chain gains of the three-rotor laws (Gains.fault_tangential)
PARAMS_SIZE = 55

# --- int info I of a law (LawData.info) -----------------------------------------------------------
SIGMA_START, SIGMA_STOP = 0, 1  # node range of the σ(λ) tape
S_START, S_STOP = 2, 3  # node range of the s(y) tape (empty when s is derived from σ)
SPEED_START, SPEED_STOP = 4, 5  # node range of the v_d(arc) tape
SIGMA_OUT = 6  # 3 output nodes of σ
S_OUT = 9  # 2 output nodes of s
SPEED_OUT = 11
HAS_S, CLOSED = 12, 13  # 0/1
TAPE_NODES = 14  # total nodes of the tapes
DS_START, DS_STOP = 15, 16  # node range of the ds tape (∂s_r/∂y_j, as Path._ds)
DS_OUT = 17  # 6 output nodes, row-major (r, j)
INFO_SIZE = 23

# --- per-mode table (LawData.modes, (5, MODE_SIZE)); mode 0 nominal, i = rotor i failed -----------
M_C = 0  # 3: torque per unit thrust
M_B = 3  # 9: torque per unit input, 3×3 row-major, zero-padded columns
M_K = 12  # number of torque inputs (3 nominal, 2 three-rotor)
M_TFI = 13  # 16: rotor thrusts from (τf, w), 4×4 row-major, zero-padded
M_MU2 = 29  # 3: μ2 = n·ω of a three-rotor law
M_CONE = 32  # 2: body torque (τp, τq) per N of coning bias (coning.bias_torque_direction)
MODE_SIZE = 34

# --- per-state record R (N, RECORD_SIZE): Linearization and LawOutput fields ----------------------
R_XI = 0  # 8: ξ (2, 4)
R_ETA = 8  # 4
R_ZETA = 12  # 2 (nominal: ψ, ψ̇)
R_MU = 14  # 2 (three-rotor)
R_MU_DOT = 16  # 2
R_DRIFT = 18  # 4
R_D = 22  # 16: D (4, 4), the three-rotor law uses the top-left 3×3
R_DET, R_LAM, R_TUBE, R_DIST = 38, 39, 40, 41
R_INPUTS = 42  # 4
R_WRENCH = 46  # 4
R_THRUSTS = 50  # 4
R_REF = 54  # 15: coning reference chains (3, 5) of α1, α2, π (zeros without a bias)
RECORD_SIZE = 69
# status record (N, 2) int64
ST_STATUS, ST_LINEARIZED = 0, 1  # after the solve (control) / before it (linearize)

# --- follower state (N, 4) and command record (N, COMMAND_SIZE) -----------------------------------
F_THRUST, F_RATE, F_MODE, F_LAM = 0, 1, 2, 3
F_PREV = 4  # 4: the previous period's rotor thrusts before the lag lead (NaN: none yet)
F_STEP = 8  # 4: the lead's low-passed thrust step per period, N
F_POSITION = 12  # 3: the position filter's estimate p̂, m (NaN: none yet)
F_VELOCITY = 15  # 3: the previous period's measured velocity, m/s
FSTATE_SIZE = 18
C_ROTORS = 0  # 4: commanded rotor thrusts
C_WRENCH = 4  # 4
C_INPUTS = 8  # 4
C_SATURATED = 12  # 4: 1.0 where clipped
C_DIST, C_SPEED, C_ARC, C_YAW_RATE, C_DET = 16, 17, 18, 19, 20
COMMAND_SIZE = 21

# --- scratch W (rows, SCRATCH_WIDTH), one per thread ---------------------------------------------
SCRATCH_WIDTH = 18  # ≥ FSTATE_SIZE and ≥ 14 (an extended state fits a row); jets use the first MAX_COEFFS columns
# tape.py: temporaries of the composite opcodes (tan, tanh, atan, small integer powers, x**y)
T_J = 0  # 2 rows
# law_kernel.py coning reference: η − ρ_π and the orbit offsets δy⁽ᵏ⁾ (rows 2..9 are otherwise free)
W_ETA_REF = 2
W_CONE_OFFSETS = 3  # 5 rows (3 columns)
# path_kernel.py
W_INPUTS = 10  # 3: tape variables
W_TABLE = 13  # 3: σ⁽ʲ⁾(λ0), row = coordinate, column = j
W_SIG = 16  # 3: jets of σ(λ(t)) (or a shifted σ⁽ˢ⁾)
W_DSIG = 19  # 3
W_DIFF = 22  # 3
W_YG = 25  # 3: first-order position jets of the gradients
W_SC = 28  # 2: s coefficients
W_FRAME = 30  # 15: five jet 3-vectors of the derived normal frame
W_ROW = 45  # 8 single-jet temporaries
W_LAMC = 53  # λ*(y(t)) coefficients
W_LAMG = 54  # first-order λ jet of the gradients
W_POINT = 55  # (3 columns) position being projected
W_CDELTA, W_CPOWER, W_CNXT = 56, 57, 58  # compose_table temporaries
# law_kernel.py
W_X = 59  # (14 columns) sanitized extended state
W_Y = 60  # 5: position derivatives y⁽ᵏ⁾ (3 columns)
W_YC = 65  # 3: their Taylor coefficients per coordinate
W_G = 68  # 3: input matrix G (4 columns)
W_OMEGA_DOT = 71  # (3 columns)
W_S = 72  # 2: time derivatives of s (5 columns)
W_PI = 74  # time derivatives of π (5 columns)
W_GRADS = 75  # 3: rows ds1, ds2, dπ
W_D = 78  # 4: D
W_LU = 82  # 4: its LU factors
W_RHS, W_U, W_SPEED, W_SPEED_IN = 86, 87, 88, 89
# follower_kernel.py / closed_loop.py
W_XE = 90  # (14 columns) extended state handed to the law
W_MEASURED = 91  # (12 columns)
W_COMMAND = 92  # (4 columns)
W_FSTATE = 93  # (FSTATE_SIZE columns) one vehicle's follower state (F_*)
W_WANTED = 94  # (4 columns) the rotor thrusts the law wants, before the allocation
W_ALLOCATED = 95  # (4 columns) the rotor commands the allocation gives
W_TRUE_POINT = 96  # (3 columns) the true position the closed loop projects for the true-state metrics
W_RECOVERY_POINT = 97  # (3 columns) the node position the recovery controller projects
W_RECOVERY_FRAME = 98  # (6 columns) σ(λ*) and the unit tangent there, for the recovery's stage residuals
W_TAPE = 99  # tape work rows start here (one per tape node)
