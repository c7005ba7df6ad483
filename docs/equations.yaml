# The paper's numbered equations (1)-(50) and where the code computes and the tests check them.
# Rendered at build time by docs/_ext/ffdrake_docs.py, which checks that every `code` entry imports (a dotted
# name) and every `tests` entry exists (a pytest node id, without parameters): a row that goes stale fails the
# build. `note` says what a row without code is (a step of a proof), or adds to a row with code.
# The production path computes the same terms in the compiled kernels behind ffdrake.systems; the reference
# functions named here are what the tests hold those kernels equal to (tests/test_fast.py).
equations:
  - eq: "1"
    what: 'equations of motion $H(q)\dot v + S(q, v) v = f$'
    code: [ffdrake.dynamics.mass_matrix, ffdrake.dynamics.coriolis_matrix]
    tests: [tests/test_dynamics.py::test_mass_matrix_equals_drake, tests/test_dynamics.py::test_bias_term_equals_drake,
            tests/test_dynamics.py::test_forward_dynamics_equal_drake,
            tests/test_dynamics.py::test_mass_matrix_dot_and_skew_symmetry]
    note: "S is one factorization of the Coriolis terms; see the robot model page"
  - eq: "2"
    what: 'blocks of $H$: locked inertia $H_b$, coupling $H_{bm}$, arm $H_m$'
    code: [ffdrake.dynamics.inertia_blocks]
    tests: [tests/test_dynamics.py::test_mass_matrix_equals_drake]
  - eq: "3"
    what: 'EE twist $\nu_e = J(q) v$, $J = [J_b\ J_m]$'
    code: [ffdrake.dynamics.ee_jacobian, ffdrake.dynamics.ee_jacobian_dot]
    tests: [tests/test_dynamics.py::test_ee_jacobian_equals_drake,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "4"
    what: 'base momentum $h_b = H_b \nu_b + H_{bm} \dot q$'
    code: [ffdrake.dynamics.base_momentum]
    tests: [tests/test_dynamics.py::test_base_momentum_equals_drake, tests/test_dynamics.py::test_paper_momentum_check]
  - eq: "5"
    what: 'momentum in T: $h = A^{-T} J_b^{-T} h_b$'
    code: [ffdrake.dynamics.adjoint_inverse_transpose]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake]
  - eq: "6"
    what: 'the adjoint $A(\tilde x)$ of the EE pose in T'
    code: [ffdrake.dynamics.adjoint]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake]
  - eq: "7"
    what: '$h = L v$, $L = A^{-T} J_b^{-T} [H_b\ H_{bm}]$'
    code: [ffdrake.dynamics.momentum_matrix, ffdrake.dynamics.momentum_matrix_direct,
           ffdrake.dynamics.momentum_matrix_dot]
    tests: [tests/test_dynamics.py::test_momentum_matrix_equals_drake,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "8"
    what: '$[\nu_e; h] = T v$, $T = [J; L]$'
    code: [ffdrake.dynamics.transformation]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "9"
    what: '$v = T^{-1} [\nu_e; h]$ (non-redundant arm)'
    code: [ffdrake.dynamics.T_N_inverse, ffdrake.dynamics.weighted_pseudoinverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
    note: "T_N^-1 with r = 0 is T^-1 (checked on the 6-DoF robot)"
  - eq: "10a-b"
    what: '$M = T^{-T} H T^{-1}$, $C = T^{-T} S T^{-1} + T^{-T} H \frac{d}{dt} T^{-1}$'
    code: [ffdrake.dynamics.transformed_dynamics]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_property_2_skew_symmetry_of_transformed_dynamics]
    note: "(24) with r = 0"
  - eq: "11"
    what: 'generalized forces $f = T^T [f_e; f_h]$'
    code: [ffdrake.dynamics.T_N]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "12"
    what: '$\tau = \hat J_m^T f_e$, the generalized Jacobian $\hat J_m$'
    code: [ffdrake.dynamics.generalized_jacobian, ffdrake.dynamics.generalized_inertia]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum,
            tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "13"
    what: 'coupled EE / momentum dynamics; an internal force keeps $\dot h = 0$'
    code: [ffdrake.dynamics.named_blocks]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "14"
    what: 'EE dynamics with the disturbance $C_{eh} h$'
    code: [ffdrake.dynamics.Terms.blocks]
    tests: [tests/test_closed_loop.py::test_pd_keeps_a_time_varying_deviation]
  - eq: "15"
    what: 'decoupling $f_e = C_{eh} h + \bar f_e$ (non-redundant)'
    code: [ffdrake.controllers.decoupling_torque, ffdrake.systems.MomentumDecouplingController]
    tests: [tests/test_closed_loop.py::test_6dof_with_zero_momentum_decoupling_equals_pd,
            tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
  - eq: "16"
    what: '$M_e \dot\nu_e + C_e \nu_e = \bar f_e$'
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
    note: "a step of the derivation: what (15) leaves of (14)"
  - eq: "17"
    what: 'EE PD $\bar f_e = -J_{\tilde x\nu}^T K \tilde x - D \nu_e$'
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.Gains]
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
  - eq: "18"
    what: '$\dot{\tilde x} = J_{\tilde x\nu}(\tilde x)\, \nu_e$, $\tilde x = [p_{TE}; 2\epsilon]$'
    code: [ffdrake.conventions.pose_error, ffdrake.conventions.representation_jacobian,
           ffdrake.controllers.representation_jacobian_dot]
    tests: [tests/test_conventions.py::test_pose_error_rate_is_representation_jacobian_times_twist,
            tests/test_conventions.py::test_pose_error_matches_drake_quaternion]
  - eq: "19"
    what: 'closed-loop EE dynamics (non-redundant)'
    tests: [tests/test_closed_loop.py::test_6dof_decoupling_converges_until_it_leaves_Q]
    note: "the closed loop of (14)-(17); checked on simulated runs"
  - eq: "20"
    what: '$[\nu_e; h; v_n] = T_N v$, $T_N = [T; N]$'
    code: [ffdrake.dynamics.T_N, ffdrake.dynamics.T_N_inverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "21"
    what: 'null-space basis: $T Z^T = 0$'
    code: [ffdrake.dynamics.nullspace_basis, ffdrake.dynamics.nullspace_basis_dot]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "22"
    what: '$\hat J_m Z_m^T = 0$'
    code: [ffdrake.dynamics.nullspace_basis]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "23"
    what: '$N = (Z H Z^T)^{-1} Z H$'
    code: [ffdrake.dynamics.nullspace_matrix, ffdrake.dynamics.nullspace_matrix_dot]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "24a-b"
    what: '$M_N = T_N^{-T} H T_N^{-1}$, $C_N = T_N^{-T} S T_N^{-1} + T_N^{-T} H \frac{d}{dt} T_N^{-1}$'
    code: [ffdrake.dynamics.transformed_dynamics, ffdrake.dynamics.T_N_inverse_dot, ffdrake.dynamics.evaluate]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_internal_force_conserves_momentum,
            tests/test_dynamics.py::test_time_derivatives_equal_finite_differences]
  - eq: "25"
    what: '$f = T_N^T [f_e; f_h; f_n]$'
    code: [ffdrake.dynamics.T_N]
    tests: [tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "26"
    what: '$\tau = \hat J_m^T f_e + \hat N^T f_n$'
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.feedback_linearization_torque,
           ffdrake.systems.MomentumDecouplingController,
           ffdrake.tracking.decoupling_tracking_torque, ffdrake.systems.TrackingController]
    tests: [tests/test_fast.py::test_decoupling_torque, tests/test_systems.py::test_blocks_evaluate_the_pure_functions,
            tests/test_tumbling.py::test_still_target_gives_the_papers_laws_exactly]
  - eq: "27"
    what: '$\hat N = (Z_m \hat H_m Z_m^T)^{-1} Z_m \hat H_m$'
    code: [ffdrake.dynamics.generalized_nullspace_matrix]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
  - eq: "28"
    what: 'block structure of $M_N$, $C_N$ (zero null-space inertia blocks)'
    code: [ffdrake.dynamics.named_blocks, ffdrake.dynamics.Terms.blocks]
    tests: [tests/test_dynamics.py::test_transformed_inertia_is_block_diagonal_spd,
            tests/test_dynamics.py::test_internal_force_conserves_momentum]
  - eq: "29a-b"
    what: '$f_e = C_{eh} h + C_{en} v_n + \bar f_e$, $f_n = C_{nh} h + C_{ne} \nu_e + \bar f_n$'
    code: [ffdrake.controllers.decoupling_torque, ffdrake.systems.MomentumDecouplingController,
           ffdrake.tracking.decoupling_tracking_from_terms]
    tests: [tests/test_closed_loop.py::test_decoupled_closed_loop_31a_holds_along_the_trajectory,
            tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q,
            tests/test_tumbling.py::test_decoupling_tracking_law_gives_the_papers_closed_loop_in_relative_coordinates]
  - eq: "28-29, thrust"
    what: '(28)-(29) with base thrusters: $\dot h = G F_b$ (the wrench moved to To), $f_e \mathrel{+}= M_{eh} G F_b - g_e$, $f_n \mathrel{+}= -g_n$ with $g = T_N^{-T} [F_b; 0]$ (see the thrusters page)'
    code: [ffdrake.controllers.thrust_compensation, ffdrake.controllers.thrust_compensation_matrix,
           ffdrake.controllers.compensated_decoupling_torque, ffdrake.momentum_management.wrench_to_target,
           ffdrake.systems.thrusters.ThrustCompensation]
    tests: [tests/test_thrusters.py::test_momentum_rate_is_the_thruster_wrench_moved_to_To,
            tests/test_thrusters.py::test_compensated_law_removes_the_thrust_from_ee_and_nullspace,
            tests/test_thrusters.py::test_two_forms_of_the_compensation_agree_and_vanish_without_thrust,
            tests/test_thrusters.py::test_ee_at_rest_feels_no_thrust_with_the_compensated_law]
    note: "an extension beyond the paper (base thrusters), not one of its equations"
  - eq: "30a-b"
    what: '$\bar f_e = -J_{\tilde x\nu}^T K \tilde x - D \nu_e$, $\bar f_n = -D_n v_n$'
    code: [ffdrake.controllers.decoupling_torque, ffdrake.controllers.Gains,
           ffdrake.tracking.feedforward, ffdrake.tuning.gains_for_bandwidth]
    tests: [tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays,
            tests/test_tumbling.py::test_packaged_tumbling_run_holds_the_grasp_point_until_it_leaves_Q,
            tests/test_tuning.py::test_every_pole_at_least_as_fast_and_damped_as_asked]
  - eq: "31a-b"
    what: 'closed-loop EE and null-space dynamics'
    tests: [tests/test_closed_loop.py::test_decoupled_closed_loop_31a_holds_along_the_trajectory,
            tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays]
    note: "the closed loop of (28)-(30); (31a) checked at logged states, (31b) by the decay of v_n"
  - eq: "32"
    what: '$Q = \{q : \sigma_{min}(\hat J_m(q)) > \sigma_0\}$'
    code: [ffdrake.dynamics.sigma_min, ffdrake.analysis.in_Q, ffdrake.analysis.sigma_margin,
           ffdrake.systems.TruthMonitor, ffdrake.tuning.propose_sigma_0]
    tests: [tests/test_analysis.py::test_paper_initial_configuration_is_in_Q,
            tests/test_tuning.py::test_sigma_0_inside_the_start_and_most_of_its_neighbourhood,
            tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q,
            tests/test_analysis.py::test_simulated_run_leaves_Q_and_trace_margins]
  - eq: "33"
    what: 'Property 2: $\chi^T (\dot M_N - 2 C_N) \chi = 0$'
    code: [ffdrake.dynamics.transformed_dynamics]
    tests: [tests/test_dynamics.py::test_property_2_skew_symmetry_of_transformed_dynamics,
            tests/test_dynamics.py::test_mass_matrix_dot_and_skew_symmetry]
  - eq: "34-44"
    what: 'bounds of Property 3, the Lyapunov function $V$, Proposition 1'
    note: "the stability proof: not computed (its conclusion, convergence in Q, is checked on simulated runs)"
    tests: [tests/test_closed_loop.py::test_decoupling_converges_and_stays_until_it_leaves_Q]
  - eq: "45a-b"
    what: 'steady drift of base and joints once $\nu_e = 0$, $v_n = 0$'
    code: [ffdrake.analysis.steady_drift_formula, ffdrake.analysis.steady_drift, ffdrake.analysis.predict_drift,
           ffdrake.synchronization.held_motion, ffdrake.synchronization.predict_window]
    tests: [tests/test_analysis.py::test_steady_drift_is_T_pinv_and_equals_45ab,
            tests/test_analysis.py::test_simulated_joint_rates_match_45b_after_convergence,
            tests/test_analysis.py::test_predicted_time_of_leaving_Q_matches_the_simulation,
            tests/test_tumbling.py::test_held_motion_holds_E_on_the_moving_G, tests/test_tumbling.py::test_window_of_a_still_target_is_the_papers_drift_prediction]
  - eq: "46"
    what: '$h = L_b \nu_b + L_m \dot q$'
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator,
           ffdrake.tracking.estimate, ffdrake.systems.TrackingEstimator]
    tests: [tests/test_closed_loop.py::test_momentum_conserved_and_estimated_exactly, tests/test_fast.py::test_estimate,
            tests/test_tumbling.py::test_decoupling_tracking_law_gives_the_papers_closed_loop_in_relative_coordinates]
  - eq: "47"
    what: '$v_n = N_b \nu_b + N_m \dot q$'
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator]
    tests: [tests/test_closed_loop.py::test_nullspace_velocity_estimated_and_decays, tests/test_fast.py::test_estimate]
  - eq: "48"
    what: '$\nu_b = J_b^{-1} (\nu_e - J_m \dot q)$'
    code: [ffdrake.controllers.estimate, ffdrake.systems.MomentumEstimator]
    tests: [tests/test_closed_loop.py::test_momentum_conserved_and_estimated_exactly, tests/test_fast.py::test_estimate]
  - eq: "49"
    what: 'PD baseline $\tau = \hat J_m^T (-J_{\tilde x\nu}^T K \tilde x - D \nu_e)$'
    code: [ffdrake.controllers.pd_torque, ffdrake.systems.GeneralizedJacobianPD,
           ffdrake.tracking.pd_tracking_torque]
    tests: [tests/test_closed_loop.py::test_pd_keeps_a_time_varying_deviation, tests/test_fast.py::test_pd_torque,
            tests/test_tumbling.py::test_still_target_gives_the_papers_laws_exactly]
  - eq: "50"
    what: 'explicit $H$-weighted pseudoinverse $T^\#$ (Appendix A)'
    code: [ffdrake.dynamics.T_N_inverse_explicit, ffdrake.dynamics.weighted_pseudoinverse]
    tests: [tests/test_dynamics.py::test_nullspace_and_inverse_structure]
