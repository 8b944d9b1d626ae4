# Mutants of the safety-critical code, run by tools/mutants.py (`make mutation`).
#
# Each mutant is ONE change to ONE file: `original` (whole lines, as in the file; the list is
# written dedented and matched at any common indentation) replaced by `replacement`
# (re-indented the same way; empty = the lines removed). `original` must occur exactly once
# in `file`: a snippet that is not found, or found twice, is an error of this list (the
# source changed: update the mutant), never a skipped mutant. `tests` are the test files
# (or node ids) run with `-x -m "not ros"` against the mutated copy; a mutant is killed when
# they fail. `issue: 18` marks the six changes of issue 18's table. A mutant that survives
# and cannot be killed (an equivalent change) carries `equivalent:` with the reason; any
# other survivor fails the run.

# ------------------------------------------------------------------ pose gate
- id: pose_gate.rotation_jumps_ignored
  issue: 18
  file: emp_core/control/pose_gate.py
  description: the pose gate ignores rotation jumps
  original: |
    return angle > self.max_jump_rad
  replacement: |
    return False
  tests: [tests/test_pose_gate.py]

- id: pose_gate.disagreeing_confirmations
  issue: 18
  file: emp_core/control/pose_gate.py
  description: any run of jumps confirms a jump, even when the confirming poses disagree
  original: |
    if self._candidate is not None and not self._is_jump(self._candidate, p):
  replacement: |
    if self._candidate is not None:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.rotation_threshold_doubled
  file: emp_core/control/pose_gate.py
  description: rotation jump threshold twice max_jump_rad
  original: |
    return angle > self.max_jump_rad
  replacement: |
    return angle > 2.0 * self.max_jump_rad
  tests: [tests/test_pose_gate.py]

- id: pose_gate.translation_threshold_x10
  file: emp_core/control/pose_gate.py
  description: translation jump threshold ten times max_jump_m
  original: |
    if dm > self.max_jump_m:
  replacement: |
    if dm > 10.0 * self.max_jump_m:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.confirm_off_by_one
  file: emp_core/control/pose_gate.py
  description: a jump needs confirm_after + 1 poses
  original: |
    if self._candidate_count < self.confirm_after:
  replacement: |
    if self._candidate_count <= self.confirm_after:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.candidate_kept_after_accept
  file: emp_core/control/pose_gate.py
  description: an accepted pose does not reset the jump candidate
  original: |
    self._candidate, self._candidate_count = None, 0
    self.last = p
  replacement: |
    self.last = p
  tests: [tests/test_pose_gate.py]

- id: pose_gate.stale_check_removed
  file: emp_core/control/pose_gate.py
  description: stale stamps accepted
  original: |
    if self.max_age > 0 and (now - stamp) > self.max_age:
  replacement: |
    if False:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.future_check_removed
  file: emp_core/control/pose_gate.py
  description: stamps from the future accepted
  original: |
    if self.max_future >= 0 and (stamp - now) > self.max_future:
  replacement: |
    if False:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.age_ignores_arrival
  file: emp_core/control/pose_gate.py
  description: a stream's age is judged by its stamps alone (a stopped clock never goes stale)
  original: |
    return max(now - self.last_time, (now if received is None else received) - self.last_arrival)
  replacement: |
    return now - self.last_time
  tests: [tests/test_pose_gate.py]

- id: pose_gate.norm_check_removed
  file: emp_core/control/pose_gate.py
  description: unnormalised quaternions renormalised instead of rejected
  original: |
    if abs(n - 1.0) > self.quat_norm_tol:
  replacement: |
    if False:
  tests: [tests/test_pose_gate.py]

- id: pose_gate.nonfinite_check_removed
  file: emp_core/control/pose_gate.py
  description: NaN poses pass the finiteness check
  original: |
    if not (
        isfinite(x) and isfinite(y) and isfinite(z)
        and isfinite(qx) and isfinite(qy) and isfinite(qz) and isfinite(qw)
    ):  # fmt: skip
  replacement: |
    if False:
  tests: [tests/test_pose_gate.py]

# ------------------------------------------------------------------ controller: watchdog and hold
- id: controller.hold_keeps_stale_twist
  issue: 18
  file: emp_ros/controller_node.py
  description: the controller's watchdog hold keeps sending the stale twist
  original: |
    twist, hold = self._zero_twist, watchdog.latch(pose)
  replacement: |
    twist, hold = self._twist, watchdog.latch(pose)
  tests: [tests/test_controller_node.py]

- id: controller.hold_pose_kept_when_tracking
  file: emp_core/control/torque_loop.py
  description: resuming tracking keeps the old hold pose (re-used at the next trip)
  original: |
    self.mode = "active"
    self.hold_pose = None
  replacement: |
    self.mode = "active"
  tests: [tests/test_controller_node.py]

- id: controller.watchdog_timeout_x10
  file: emp_ros/controller_node.py
  description: the watchdog trips ten times later than watchdog_timeout
  original: |
    fresh = twist_ns is not None and now_ns > 0 and now_ns - twist_ns <= self._watchdog_ns
  replacement: |
    fresh = twist_ns is not None and now_ns > 0 and now_ns - twist_ns <= 10 * self._watchdog_ns
  tests: [tests/test_controller_node.py]

- id: controller.tracks_before_first_clock
  file: emp_ros/controller_node.py
  description: a twist is tracked before the first /clock (node clock at 0, age unknown)
  original: |
    fresh = twist_ns is not None and now_ns > 0 and now_ns - twist_ns <= self._watchdog_ns
  replacement: |
    fresh = twist_ns is not None and now_ns - twist_ns <= self._watchdog_ns
  tests: [tests/test_controller_node.py]

- id: controller.fused_hold_pose_relatched
  file: emp_ros/controller_node.py
  description: the compiled tick re-latches the hold pose every tick (the arm drifts with any push)
  original: |
    hold_pose = self.watchdog.hold_pose
    if hold_pose is None:
  replacement: |
    hold_pose = self.watchdog.hold_pose
    if True:
  tests: [tests/test_controller_node.py]

- id: controller.hold_pose_relatched
  file: emp_core/control/torque_loop.py
  description: the hold pose is re-latched every tick (the arm drifts with any push)
  original: |
    if self.hold_pose is None:
        self.hold_pose = pose.copy()
    return self.hold_pose
  replacement: |
    self.hold_pose = pose.copy()
    return self.hold_pose
  tests: [tests/test_controller_node.py]

- id: controller.nonfinite_torque_published
  file: emp_ros/controller_node.py
  description: a non-finite torque is published instead of the gravity fallback
  original: |
    if not math.isfinite(r):
        return None
  replacement: |
    pass
  tests: [tests/test_controller_node.py]

- id: tick_kernel.nan_state_from_bytes_used
  file: emp_core/control/tick_kernel.py
  description: the tick from message bytes computes on a non-finite joint state
  original: |
    if not math.isfinite(s):
        return 3, 0, 0, 0, 0.0
  replacement: |
    if False:
        return 3, 0, 0, 0, 0.0
  tests: [tests/test_tick_kernel.py]

- id: controller.nan_twist_accepted
  file: emp_core/control/torque_loop.py
  description: a non-finite desired twist is accepted
  original: |
    isfinite = math.isfinite
  replacement: |
    isfinite = bool
  tests: [tests/test_controller_node.py]

- id: controller.twist_frame_unchecked
  file: emp_core/control/torque_loop.py
  description: a desired twist in another frame is accepted
  original: |
    if frame and frame != base_frame:
  replacement: |
    if False:
  tests: [tests/test_controller_node.py]

- id: controller.twist_not_clipped
  file: emp_core/control/torque_loop.py
  description: desired twists above max_linear_speed / max_angular_speed are not clipped
  original: |
    if sv > max_linear_speed:
        twist[:3] *= max_linear_speed / sv
  replacement: |
    pass
  tests: [tests/test_controller_node.py]

- id: impedance.hold_spring_removed
  file: emp_core/control/impedance.py
  description: hold mode without the spring to the latched pose
  original: |
    if hold_pose is not None:
        wrench += _pose_error_wrench_impl(
  replacement: |
    if False:
        wrench += _pose_error_wrench_impl(
  tests: [tests/test_impedance.py, tests/test_controller_node.py]

- id: impedance.hold_uses_ds_damping
  file: emp_core/control/impedance.py
  description: hold mode keeps the DS damping instead of the isotropic brake
  original: |
    else:  # hold: isotropic brake (the DS basis is kept for when tracking resumes)
        D = gn._hold_D
  replacement: |
    else:  # hold: isotropic brake (the DS basis is kept for when tracking resumes)
        D, _ = ds_damping_lists([0.0, 0.0, 0.0], gn._lam_t, self._basis_cols, gn.speed_threshold)
  tests: [tests/test_impedance.py, tests/test_controller_node.py]

- id: impedance.rate_limit_removed
  file: emp_core/control/impedance.py
  description: the torque rate limit is not applied
  original: |
    step = gn.torque_rate_limit * gn.control_period
  replacement: |
    step = math.inf
  tests: [tests/test_impedance.py]

- id: impedance.torque_not_saturated
  file: emp_core/control/impedance.py
  description: the torque magnitude limit is not applied
  original: |
    out = np.minimum(np.maximum(total, gn._neg_limits), gn.torque_limits)
  replacement: |
    out = total
  tests: [tests/test_impedance.py]

- id: impedance.rate_not_final
  file: emp_core/control/impedance.py
  description: where g(q) moved the magnitude bounds, the magnitude clip may break the rate limit
  original: |
    if (u_rl != u).any():
  replacement: |
    if False:
  tests: [tests/test_impedance.py]

- id: impedance_kernel.rate_limit_removed
  file: emp_core/control/impedance_kernel.py
  description: the compiled law does not rate-limit the command (the controller's default path)
  original: |
    lo, hi = last[j] - step, last[j] + step
  replacement: |
    lo, hi = -math.inf, math.inf
  tests: [tests/test_impedance.py]

- id: impedance_kernel.torque_not_saturated
  file: emp_core/control/impedance_kernel.py
  description: the compiled law does not clip |g + u| to the torque limits
  original: |
    o = _clamp(total, -lim[j], lim[j])
  replacement: |
    o = total
  tests: [tests/test_impedance.py]

- id: dynamics_kernel.gravity_sign_flipped
  issue: 19
  file: emp_core/robot/dynamics_kernel.py
  description: the compiled rigid-body terms accelerate the base with +gravity (g(q) flips)
  original: |
    ap[i] = -tcp[i]
  replacement: |
    ap[i] = tcp[i]
  tests: [tests/test_dynamics_kernel.py]

- id: dynamics_kernel.indefinite_mass_accepted
  issue: 19
  file: emp_core/robot/dynamics_kernel.py
  description: the compiled terms invert a mass matrix that is not positive definite
  original: |
    if not s > 0.0:
        return 0
    d = math.sqrt(s)
    M[j, j] = d
  replacement: |
    d = math.sqrt(abs(s))
    M[j, j] = d
  tests: [tests/test_dynamics_kernel.py]

- id: robot_model.kernel_not_checked_against_pinocchio
  issue: 19
  file: emp_core/robot/model.py
  description: compiled terms that disagree with pinocchio are used anyway
  original: |
    if not np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0):
        raise InvalidInputError(f"compiled terms differ from pinocchio at q={q}")
  replacement: |
    pass
  tests: [tests/test_dynamics_kernel.py]

- id: impedance.non_finite_u_kept_as_rate_reference
  issue: 19
  file: emp_core/control/impedance.py
  description: a non-finite tick becomes the rate limit's reference (the fallback is NaN)
  original: |
    self._basis_cols = basis
    if math.isfinite(float(u @ u)):  # a non-finite u is never the rate limit's reference
        self._last_cmd = u
  replacement: |
    self._basis_cols = basis
    self._last_cmd = u
  tests: [tests/test_impedance.py]

- id: tick_kernel.non_finite_torque_accepted
  issue: 19
  file: emp_core/control/tick_kernel.py
  description: the fused controller tick returns a non-finite torque as done
  original: |
    if not (math.isfinite(ratio) and math.isfinite(uu)):
        return 2, n_rate, n_sat, n_vel, ratio
  replacement: |
    pass
  tests: [tests/test_tick_kernel.py]

- id: tick_kernel.hold_pose_not_latched
  issue: 19
  file: emp_core/control/tick_kernel.py
  description: the fused tick does not latch this tick's pose when the hold starts
  original: |
    if hold == 2:
        for i in range(7):
            hold_pose[i] = pose[i]
  replacement: |
    pass
  tests: [tests/test_tick_kernel.py]

- id: impedance.gravity_always_added
  file: emp_core/control/impedance.py
  description: gravity_compensation false still commands gravity (libfranka would add it twice)
  original: |
    if gn.gravity_compensation:
        total = g + cmd_rl
  replacement: |
    if True:
        total = g + cmd_rl
  tests: [tests/test_impedance.py]

- id: impedance.command_magnitude_unchecked
  file: emp_core/control/impedance.py
  description: without gravity compensation only g + u is bounded, not the command u itself
  original: |
    out = u = np.minimum(np.maximum(u, gn._neg_limits), lim)
  replacement: |
    out = u
  tests: [tests/test_impedance.py]

- id: impedance.velocity_guard_removed
  file: emp_core/control/impedance.py
  description: the joint velocity guard never acts
  original: |
    if over.max() > 0.0:
  replacement: |
    if False:
  tests: [tests/test_impedance.py]

- id: impedance.velocity_guard_keeps_drive
  file: emp_core/control/impedance.py
  description: near dq_max the torque driving the joint faster is not scaled down (brake only)
  original: |
    cmd = np.where(driving, cmd * scale, cmd)
  replacement: ""
  tests: [tests/test_impedance.py]

- id: impedance.fallback_jumps
  file: emp_core/control/impedance.py
  description: the fallback jumps to gravity compensation instead of going there at the rate limit
  original: |
    return self._limit(np.zeros(7), g)[0]
  replacement: |
    self._last_cmd = np.zeros(7)
    return g.copy() if self.gains.gravity_compensation else np.zeros(7)
  tests: [tests/test_impedance.py]

- id: controller.velocity_guard_not_configured
  file: emp_core/control/torque_loop.py
  description: the node builds its gains without the joint velocity guard
  original: |
    joint_velocity_limits=dq,
  replacement: |
    joint_velocity_limits=None,
  tests: [tests/test_controller_node.py]

# ------------------------------------------------------------------ certificate
- id: certificate.sampled_vdot_ignored
  issue: 18
  file: emp_core/ds/certificate.py
  description: the certificate ignores its sampled (position) Vdot check
  original: |
    if not np.isfinite(pos_vdot) or pos_vdot >= 0.0:
        failures.append(f"sampled position Vdot not negative (max Vdot/|e|^2 = {pos_vdot:.3g})")
  replacement: |
    pass
  tests: [tests/test_certificate.py]

- id: certificate.sampled_orientation_vdot_ignored
  file: emp_core/ds/certificate.py
  description: the certificate ignores its sampled orientation Vdot check
  original: |
    if not np.isfinite(ori_vdot) or ori_vdot >= 0.0:
        failures.append(f"sampled orientation Vdot not negative (max Vdot/|z|^2 = {ori_vdot:.3g})")
  replacement: |
    pass
  tests: [tests/test_certificate.py]

- id: certificate.no_samples_around_attractor
  file: emp_core/ds/certificate.py
  description: the sampled check draws around the Gaussians only, none around the attractor
  original: |
    pts[: g.shape[0]] = center + scale * g
  replacement: ""
  tests: [tests/test_certificate.py]

- id: certificate.orientation_samples_not_clipped
  file: emp_core/ds/certificate.py
  description: orientation samples outside the chart's domain (|z| > 1.5 rad) are kept
  original: |
    _CHART_RADIUS = 1.5
  replacement: |
    _CHART_RADIUS = 1e300
  tests: [tests/test_certificate.py]

- id: certificate.position_lmi_ignored
  file: emp_core/ds/certificate.py
  description: the position LMIs are not checked
  original: |
    if (pos_lmi > -margin).any():
  replacement: |
    if False:
  tests: [tests/test_certificate.py]

- id: certificate.orientation_lmi_ignored
  file: emp_core/ds/certificate.py
  description: the orientation LMIs are not checked
  original: |
    if (ori_lmi > -margin).any():
  replacement: |
    if False:
  tests: [tests/test_certificate.py]

- id: certificate.margin_sign_flipped
  file: emp_core/ds/certificate.py
  description: the LMIs are checked against +margin instead of -margin
  original: |
    if (pos_lmi > -margin).any():
  replacement: |
    if (pos_lmi > margin).any():
  tests: [tests/test_certificate.py]

- id: certificate.p_definiteness_ignored
  file: emp_core/ds/certificate.py
  description: an indefinite P is not flagged
  original: |
    if p_min <= 0.0:
  replacement: |
    if False:
  tests: [tests/test_certificate.py]

- id: certificate.nonfinite_not_short_cut
  file: emp_core/ds/certificate.py
  description: non-finite parameters are not reported as such
  original: |
    if not finite:
  replacement: |
    if False:
  tests: [tests/test_certificate.py]

- id: certificate.ok_always
  file: emp_core/ds/certificate.py
  description: the report says ok whatever failed
  original: |
    ok=not failures,
  replacement: |
    ok=True,
  tests: [tests/test_certificate.py]

# ------------------------------------------------------------------ adapters and their failure handling
- id: runtime.report_ok_ignored
  issue: 18
  file: emp_core/adapt/runtime.py
  description: AdaptiveServer ignores report.ok
  original: |
    elif report is not None and not getattr(report, "ok", True):
  replacement: |
    elif False:
  tests: [tests/test_runtime.py]

- id: runtime.missing_policy_served
  file: emp_core/adapt/runtime.py
  description: AdaptiveServer serves a result without a policy (None)
  original: |
    if result is None or getattr(result, "policy", None) is None:
  replacement: |
    if result is None:
  tests: [tests/test_runtime.py]

- id: runtime.exception_kills_worker
  file: emp_core/adapt/runtime.py
  description: an adapter exception other than arithmetic ends the worker thread
  original: |
    except Exception as exc:  # noqa: BLE001 - any failure keeps the last valid policy
  replacement: |
    except ArithmeticError as exc:  # noqa: BLE001 - any failure keeps the last valid policy
  tests: [tests/test_runtime.py]

- id: runtime.on_swap_after_failure
  file: emp_core/adapt/runtime.py
  description: on_swap (the node's publish hook) also runs after a failed adaptation
  original: |
    if not error and result is not None and self._on_swap is not None:
  replacement: |
    if result is not None and self._on_swap is not None:
  tests: [tests/test_runtime.py]

- id: elastic.keypose_offset_not_rotated
  issue: 18
  file: emp_core/adapt/elastic.py
  description: the end keypose offset is not rotated with the object (added in the base frame)
  original: |
    target = compose_poses_floats(poses[task.end.object], task.end.keypose)
  replacement: |
    target = compose_poses_floats(poses[task.end.object], task.end.keypose)
    target[:3] = poses[task.end.object][:3] + task.end.keypose[:3]
  tests: [tests/test_elastic.py]

- id: elastic.start_keypose_offset_not_rotated
  file: emp_core/adapt/elastic.py
  description: the start keypose offset is not rotated with the start object
  original: |
    start = compose_poses_floats(poses[str(task.start.object)], task.start.keypose)
  replacement: |
    start = compose_poses_floats(poses[str(task.start.object)], task.start.keypose)
    start[:3] = poses[str(task.start.object)][:3] + task.start.keypose[:3]
  tests: [tests/test_elastic.py]

- id: elastic.target_quaternion_sign_kept
  file: emp_core/adapt/elastic.py
  description: the target quaternion is not flipped to w >= 0
  original: |
    if target[6] < 0.0:
        target[3:] = -target[3:]
  replacement: |
    pass
  tests: [tests/test_elastic.py]
  equivalent: >-
    q and -q are one orientation and nothing downstream depends on the sign: QuaternionDs
    stores its attractor with w >= 0, the charts are hemisphere-flipped, rotation matrices
    are quadratic in q (the adapted policies are bit-identical with either sign: 10 random
    pose sets, max difference 0)

- id: elastic.certificate_failure_served
  file: emp_core/adapt/elastic.py
  description: an adapted policy that fails its certificate is returned (and becomes current)
  original: |
    if not cert.ok:
        raise AdaptationError("adapted policy failed its certificate: " + cert.summary())
  replacement: |
    pass
  tests: [tests/test_elastic.py]

- id: elastic.failure_reported_ok
  file: emp_core/adapt/adapter.py
  description: a failed adaptation is reported with ok=True
  original: |
    ok=False, reason=reason, latency_s=latency, stage_latency_s=dict(stages)
  replacement: |
    ok=True, reason=reason, latency_s=latency, stage_latency_s=dict(stages)
  tests: [tests/test_elastic.py]

- id: elastic.target_workspace_unchecked
  file: emp_core/adapt/elastic.py
  description: the derived target end-effector pose is not checked against the workspace
  original: |
    target = compose_poses_floats(poses[task.end.object], task.end.keypose)
    self.validator.position(target[:3], "target end-effector pose")
  replacement: |
    target = compose_poses_floats(poses[task.end.object], task.end.keypose)
  tests: [tests/test_elastic.py]

- id: elastic.workspace_lower_bound_unchecked
  file: emp_core/adapt/validation.py
  description: positions below the workspace box's lower corner are accepted
  original: |
    if any(v < a for v, a in zip(xs, lo.tolist(), strict=True)) or any(
  replacement: |
    if False or any(
  tests: [tests/test_elastic.py]

- id: elastic.quaternion_norm_unchecked
  file: emp_core/adapt/validation.py
  description: object poses with a far-from-unit quaternion are renormalised, not rejected
  original: |
    if abs(n - 1.0) > self.quaternion_tol:
  replacement: |
    if False:
  tests: [tests/test_elastic.py]

- id: baseline.certificate_failure_served
  file: emp_core/adapt/baseline.py
  description: the rigid baseline returns a policy that failed its certificate
  original: |
    if not cert.ok:
        raise AdaptationError("rigidly moved policy failed its certificate: " + cert.summary())
  replacement: |
    pass
  tests: [tests/test_elastic.py]

- id: baseline.dynamics_not_rotated
  file: emp_core/adapt/rigid.py
  description: a rigid motion of a policy (the baseline's, a moved segment's) moves the Gaussians but not the position A_k
  original: |
    R[None] @ np.asarray(pos.A) @ RT,
  replacement: |
    np.asarray(pos.A),
  tests: [tests/test_elastic.py, tests/test_rigid_moves.py]

# ------------------------------------------------------------------ sequencer activation
- id: sequencer.orientation_ignored
  file: emp_core/tasks/sequencer.py
  description: a segment completes on its position alone (orientation error ignored)
  original: |
    if dx > self.position_tol or da > self.orientation_tol:
  replacement: |
    if dx > self.position_tol:
  tests: [tests/test_sequencer.py]

- id: sequencer.position_tol_x10
  file: emp_core/tasks/sequencer.py
  description: a segment completes within ten times position_tol
  original: |
    if dx > self.position_tol or da > self.orientation_tol:
  replacement: |
    if dx > 10.0 * self.position_tol or da > self.orientation_tol:
  tests: [tests/test_sequencer.py]

- id: sequencer.stale_attractor_completes
  file: emp_core/tasks/sequencer.py
  description: completion is not checked against the goal from the newest object poses
  original: |
    if goal is not None and (
  replacement: |
    if False and (
  tests: [tests/test_sequencer.py]

- id: sequencer.no_dwell
  file: emp_core/tasks/sequencer.py
  description: the next segment activates without waiting dwell_s after a gripper event
  original: |
    if t < self._wait_until:
  replacement: |
    if False:
  tests: [tests/test_sequencer.py]

- id: sequencer.uncertified_installed
  file: emp_core/tasks/sequencer.py
  description: a segment result with report.ok False is installed
  original: |
    if pol is None or rep is None or not getattr(rep, "ok", False):
  replacement: |
    if pol is None:
  tests: [tests/test_sequencer.py]

- id: sequencer.adapter_exception_propagates
  file: emp_core/tasks/sequencer.py
  description: a segment adapter's exception propagates instead of a failed entry
  original: |
    except Exception as exc:  # noqa: BLE001 - reported, never served
  replacement: |
    except ArithmeticError as exc:  # noqa: BLE001 - reported, never served
  tests: [tests/test_sequencer.py]

- id: sequencer.finished_segment_overwritten
  file: emp_core/tasks/sequencer.py
  description: a segment finished while the adaptation ran is overwritten by its result
  original: |
    if k < self._active:
        continue  # finished while we adapted: left alone
  replacement: |
    pass
  tests: [tests/test_sequencer.py]

# ------------------------------------------------------------------ simulator command checks
- id: sim.length_check_removed
  file: sim/robot.py
  description: torque commands of the wrong length are not rejected
  original: |
    if arr.shape != (7,):
        self._n_rejected_length += 1
  replacement: |
    if False:
        self._n_rejected_length += 1
  tests: [tests/test_sim.py]

- id: sim.nonfinite_check_removed
  file: sim/robot.py
  description: non-finite torque commands are not rejected
  original: |
    if not np.isfinite(arr).all():
        self._n_rejected_nonfinite += 1
  replacement: |
    if False:
        self._n_rejected_nonfinite += 1
  tests: [tests/test_sim.py]

- id: sim.rejection_keeps_last_command
  file: sim/robot.py
  description: a rejected non-finite command keeps the previous torque instead of braking
  original: |
    self._n_rejected_nonfinite += 1
    self.brake("rejected")
  replacement: |
    self._n_rejected_nonfinite += 1
  tests: [tests/test_sim.py]

- id: sim.valid_command_keeps_brake
  file: sim/robot.py
  description: a valid command after a rejected one does not release the brake
  original: |
    self._braking = False
    self._last_valid_step = self.steps
  replacement: |
    self._last_valid_step = self.steps
  tests: [tests/test_sim.py]

- id: sim.command_timeout_ignored
  file: sim/robot.py
  description: the command timeout never brakes
  original: |
    if self.steps + i - self._last_valid_step >= timeout_steps:
  replacement: |
    if False:
  tests: [tests/test_sim.py]

- id: sim.clamp_removed
  file: sim/robot.py
  description: torque commands are not clamped to tau_max
  original: |
    np.clip(arr, -self.tau_max, self.tau_max, out=buf)
  replacement: |
    buf[:] = arr
  tests: [tests/test_sim.py]

- id: sim.lower_clamp_x2
  file: sim/robot.py
  description: negative torques clamped at -2 tau_max
  original: |
    np.clip(arr, -self.tau_max, self.tau_max, out=buf)
  replacement: |
    np.clip(arr, -2.0 * self.tau_max, self.tau_max, out=buf)
  tests: [tests/test_sim.py]

- id: sim.clamp_not_reported
  file: sim/robot.py
  description: a clamped command is reported OK
  original: |
    code = TorqueCheck.CLAMPED
  replacement: |
    code = TorqueCheck.OK
  tests: [tests/test_sim.py]
