# The paper's numbered equations (1)-(50) and where the code computes and the tests check them.
# Rendered at build time by docs/_ext/ffdrake_docs.py, which checks that every `code` entry imports (a dotted
# name) and every `tests` entry exists (a pytest node id, without parameters): a row that goes stale fails the
# build. `note` says what a row without code is (a step of a proof), or adds to a row with code.
# The production path computes the same terms in the compiled kernels behind ffdrake.systems; the reference
# functions named here are what the tests hold those kernels equal to (tests/test_fast.py).
equations:
  - eq: "1"
    what: "equations of motion H(q) v' + S(q, v) v = f"
    code: [ffdrake.dynamics.mass_matrix, ffdrake.dynamics.coriolis_matrix]
    tests: [tests/test_dynamics.py::test_mass_matrix_equals_drake, tests/test_dynamics.py::test_bias_term_equals_drake,
            tests/test_dynamics.py::test_forward_dynamics_equal_drake,
            tests/test_dynamics.py::test_mass_matrix_dot_and_skew_symmetry]
    note: "S is one factorization of the Coriolis terms; see the robot model page"
  - eq: "2"
    what: "blocks of H: locked inertia H_b, coupling H_bm, manipulator H_m"
    code: [ffdrake.dynamics.inertia_blocks]
    tests: [tests/test_dynamics.py::test_mass_matrix_equals_drake]
  - eq: "3"
    what: "end-effector twist nu_e = J(q) v, J = [J_b J_m]"
    code: [ffdrake.dynamics.ee_jacobian, ffdrake.dynamics.ee_jacobian_dot]
    tests: [tests/test_dynamics.py::test_ee_jacobian_equals_drake,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "4"
    what: "base momentum h_b = H_b nu_b + H_bm q'"
    code: [ffdrake.dynamics.base_momentum]
    tests: [tests/test_dynamics.py::test_base_momentum_equals_drake, tests/test_dynamics.py::test_paper_momentum_check]
  - eq: "5"
    what: "momentum in the target frame h = A^-T J_b^-T h_b"
    code: [ffdrake.dynamics.adjoint_inverse_transpose]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake]
  - eq: "6"
    what: "the adjoint A of the EE pose in T"
    code: [ffdrake.dynamics.adjoint]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake]
  - eq: "7"
    what: "h = L v, L = A^-T J_b^-T [H_b H_bm]"
    code: [ffdrake.dynamics.momentum_matrix, ffdrake.dynamics.momentum_matrix_direct,
           ffdrake.dynamics.momentum_matrix_dot]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "8"
    what: "the transformation [nu_e; h] = T v, T = [J; L]"
    code: [ffdrake.dynamics.transformation]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "9"
    what: "v = T^-1 [nu_e; h] (non-redundant arm)"
    code: [ffdrake.dynamics.T_N_inverse, ffdrake.dynamics.weighted_pseudoinverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
    note: "T_N^-1 with r = 0 is T^-1 (checked on the 6-DoF robot)"
  - eq: "10a-b"
    what: "transformed dynamics M = T^-T H T^-1, C = T^-T S T^-1 + T^-T H d/dt T^-1 (non-redundant)"
    code: [ffdrake.dynamics.transformed_dynamics]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_property_2_skew_symmetry_of_transformed_dynamics]
    note: "(24) with r = 0"
  - eq: "11"
    what: "generalized forces f = T^T [f_e; f_h]"
    code: [ffdrake.dynamics.T_N]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "12"
    what: "joint torques tau = Jhat_m^T f_e, the generalized Jacobian Jhat_m"
    code: [ffdrake.dynamics.generalized_jacobian, ffdrake.dynamics.generalized_inertia]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum,
            tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "13"
    what: "the coupled EE / momentum dynamics; an internal force leaves h' = 0"
    code: [ffdrake.dynamics.named_blocks]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "14"
    what: "EE dynamics with the momentum disturbance C_eh h"
    code: [ffdrake.dynamics.Terms.blocks]
    tests: [tests/test_closed_loop.py::test_pd_keeps_a_time_varying_deviation]
  - eq: "15"
    what: "momentum decoupling f_e = C_eh h + f_bar_e (non-redundant)"
    code: [ffdrake.controllers.decoupling_torque, ffdrake.systems.MomentumDecouplingController]
    tests: [tests/test_closed_loop.py::test_6dof_with_zero_momentum_decoupling_equals_pd,
            tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
  - eq: "16"
    what: "the decoupled EE dynamics M_e nu_e' + C_e nu_e = f_bar_e"
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
    note: "a step of the derivation: what (15) leaves of (14)"
  - eq: "17"
    what: "EE pose PD f_bar_e = -J_x~nu^T K x~ - D nu_e"
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.Gains]
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
  - eq: "18"
    what: "pose error rate x~' = J_x~nu(x~) nu_e, x~ = [p_TE; 2 eps]"
    code: [ffdrake.conventions.pose_error, ffdrake.conventions.representation_jacobian,
           ffdrake.controllers.representation_jacobian_dot]
    tests: [tests/test_conventions.py::test_pose_error_rate_is_representation_jacobian_times_twist,
            tests/test_conventions.py::test_pose_error_matches_drake_quaternion]
  - eq: "19"
    what: "the closed-loop EE dynamics (non-redundant)"
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
    note: "the closed loop of (14)-(17); checked on simulated runs"
  - eq: "20"
    what: "the augmented transformation [nu_e; h; v_n] = T_N v, T_N = [T; N]"
    code: [ffdrake.dynamics.T_N, ffdrake.dynamics.T_N_inverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "21"
    what: "the null-space basis: T Z^T = 0"
    code: [ffdrake.dynamics.nullspace_basis, ffdrake.dynamics.nullspace_basis_dot]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "22"
    what: "Jhat_m Z_m^T = 0"
    code: [ffdrake.dynamics.nullspace_basis]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "23"
    what: "dynamically consistent null-space matrix N = (Z H Z^T)^-1 Z H"
    code: [ffdrake.dynamics.nullspace_matrix, ffdrake.dynamics.nullspace_matrix_dot]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "24a-b"
    what: "transformed dynamics M_N = T_N^-T H T_N^-1, C_N = T_N^-T S T_N^-1 + T_N^-T H d/dt T_N^-1"
    code: [ffdrake.dynamics.transformed_dynamics, ffdrake.dynamics.T_N_inverse_dot, ffdrake.dynamics.evaluate]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_internal_force_conserves_momentum,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "25"
    what: "generalized forces f = T_N^T [f_e; f_h; f_n]"
    code: [ffdrake.dynamics.T_N]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "26"
    what: "joint torques tau = Jhat_m^T f_e + Nhat^T f_n"
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.feedback_linearization_torque,
           ffdrake.systems.MomentumDecouplingController]
    tests: [tests/test_fast.py::test_decoupling_torque, tests/test_systems.py::test_blocks_evaluate_the_pure_functions]
  - eq: "27"
    what: "generalized null-space matrix Nhat = (Z_m Hhat_m Z_m^T)^-1 Z_m Hhat_m"
    code: [ffdrake.dynamics.generalized_nullspace_matrix]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "28"
    what: "block structure of M_N and C_N (zero inertia blocks of the null space)"
    code: [ffdrake.dynamics.named_blocks, ffdrake.dynamics.Terms.blocks]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "29a-b"
    what: "momentum decoupling f_e = C_eh h + C_en v_n + f_bar_e, f_n = C_nh h + C_ne nu_e + f_bar_n"
    code: [ffdrake.controllers.decoupling_torque, ffdrake.systems.MomentumDecouplingController]
    tests: [tests/test_closed_loop.py::test_decoupled_closed_loop_31a_holds_along_the_trajectory,
            tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q]
  - eq: "30a-b"
    what: "PD terms f_bar_e = -J_x~nu^T K x~ - D nu_e, f_bar_n = -D_n v_n"
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.Gains]
    tests: [tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays]
  - eq: "31a-b"
    what: "the closed-loop EE and null-space dynamics"
    tests: [tests/test_closed_loop.py::test_decoupled_closed_loop_31a_holds_along_the_trajectory,
            tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays]
    note: "the closed loop of (28)-(30); (31a) checked at logged states, (31b) by the decay of v_n"
  - eq: "32"
    what: "the region Q = {q : sigma_min(Jhat_m(q)) > sigma_0}"
    code: [ffdrake.dynamics.sigma_min, ffdrake.analysis.in_Q, ffdrake.analysis.sigma_margin,
           ffdrake.systems.TruthMonitor]
    tests: [tests/test_analysis.py::test_paper_initial_configuration_is_in_Q,
            tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q,
            tests/test_analysis.py::test_simulated_run_leaves_Q_and_trace_margins]
  - eq: "33"
    what: "Property 2: chi^T (M_N' - 2 C_N) chi = 0"
    code: [ffdrake.dynamics.transformed_dynamics]
    tests: [tests/test_dynamics.py::test_property_2_skew_symmetry_of_transformed_dynamics,
            tests/test_dynamics.py::test_mass_matrix_dot_and_skew_symmetry]
  - eq: "34-44"
    what: "bounds of Property 3, the Lyapunov function V and the steps of Proposition 1"
    note: "the stability proof: not computed (its conclusion, convergence in Q, is checked on simulated runs)"
    tests: [tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q]
  - eq: "45a-b"
    what: "the steady drift of base and joints once nu_e = 0, v_n = 0"
    code: [ffdrake.analysis.steady_drift_formula, ffdrake.analysis.steady_drift, ffdrake.analysis.predict_drift]
    tests: [tests/test_analysis.py::test_steady_drift_is_T_pinv_and_equals_45ab,
            tests/test_analysis.py::test_simulated_joint_rates_match_45b_after_convergence,
            tests/test_analysis.py::test_predicted_time_of_leaving_Q_matches_the_simulation]
  - eq: "46"
    what: "momentum estimate h = L_b nu_b + L_m q'"
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator]
    tests: [tests/test_closed_loop.py::test_momentum_conserved_and_estimated_exactly, tests/test_fast.py::test_estimate]
  - eq: "47"
    what: "null-space velocity estimate v_n = N_b nu_b + N_m q'"
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator]
    tests: [tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays, tests/test_fast.py::test_estimate]
  - eq: "48"
    what: "base twist from the EE twist nu_b = J_b^-1 (nu_e - J_m q')"
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator]
    tests: [tests/test_closed_loop.py::test_momentum_conserved_and_estimated_exactly, tests/test_fast.py::test_estimate]
  - eq: "49"
    what: "the baseline generalized-Jacobian PD tau = Jhat_m^T (-J_x~nu^T K x~ - D nu_e)"
    code: [ffdrake.controllers.pd_torque, ffdrake.systems.GeneralizedJacobianPD]
    tests: [tests/test_closed_loop.py::test_pd_keeps_a_time_varying_deviation, tests/test_fast.py::test_pd_torque]
  - eq: "50"
    what: "the explicit H-weighted pseudoinverse T^# (Appendix A)"
    code: [ffdrake.dynamics.T_N_inverse_explicit, ffdrake.dynamics.weighted_pseudoinverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
