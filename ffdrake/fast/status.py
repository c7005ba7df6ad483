"""The kernels' status codes: OK, or which matrix was singular (FastModel.check_status turns each into the
reference path's SingularConfigurationError, worded in ffdrake.dynamics)."""

OK = 0
SINGULAR_JHAT = 1  # sigma_min(Jhat_m) <= dynamics.SIGMA_FLOOR
SINGULAR_TS = 2  # cond_2(T_s) > dynamics.COND_LIMIT (or an exactly singular T_s)
SINGULAR_JB = 3  # J_b in (48)
SINGULAR_HB = 4  # H_b in (12)
SINGULAR_G = 5  # Z H Z^T in (23)
SINGULAR_TN = 6  # T_N in (24)
# the matrix of dynamics.SINGULAR_MATRICES each of the last four names
SINGULAR_MATRIX = {SINGULAR_JB: "J_b", SINGULAR_HB: "H_b", SINGULAR_G: "Z H Z^T", SINGULAR_TN: "T_N"}
