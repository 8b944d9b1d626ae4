"""What the simulator node decides, without ROS: the rclpy node :mod:`sim.sim_node` is its shell.

The topics and parameters are :mod:`sim.sim_node`'s; its timing modes and its brake are below.

- :mod:`sim.node.config`: the node's parameters (:class:`~sim.node.config.SimNodeConfig`).
- :mod:`sim.node.commands`: which torque commands are applied (stamp tags), and the checks of
  the gripper, wrench and set-pose inputs.
- :mod:`sim.node.timing`: lockstep pacing, the realtime clock and the publication schedules.
- :mod:`sim.node.status`: the status values and the level of a report.
- :mod:`sim.node.camera`: the camera stream (frame schedule, worker or inline rendering).

Timing modes (parameter ``mode``)
---------------------------------
``lockstep`` (default; deterministic): after publishing the state of step k (stamp
t_k = k * dt) the simulator waits for ONE torque message, applies it for
``control_decimation`` physics steps, then publishes the state of the next control period.
Convention: *the next torque message received after the state at t_k was published answers
t_k.* A message that is rejected (wrong length, non-finite) still answers: the brake is applied
for that period (see below). Optional exact matching: a controller may tag its answer
with the stamp it answers, ``layout.dim[0] = MultiArrayDimension(label="stamp",
size=stamp.sec, stride=stamp.nanosec)``; tagged answers to another stamp are dropped as stale
(counted). Start-up: the initial state is published at construction and again whenever a
new torque publisher or joint-state subscriber appears before the first answer. If no answer
arrives within ``lockstep_timeout_s`` (wall) the timeout is counted and, by
``lockstep_on_timeout``, the state (and the ground truth) is re-published unchanged
(``republish``, the clock does not move) or the held torque -- the brake once it is
``command_timeout_s`` old -- is applied for one control period (``step``). The
joint-state/torque exchange is RELIABLE keep-last: a lost state would stall the loop until
the timeout.

``realtime``: a wall-clock timer at the control rate advances the physics to
``realtime_factor`` * wall time (at most ``max_catchup_steps`` per tick; the rest of a backlog
is dropped), applying the latest valid torque. Commands are applied when they arrive; an
untagged one counts as current, a tagged one (the controller node tags every answer) only if
it answers a state already published and not older than ``command_max_age_s`` (the default
0.02 s covers the answer to the state before the last tick even after a catch-up of 20 steps);
otherwise it is dropped (``stale_commands``, ``future_commands``) and the previous command or
the brake stays. The rules are :class:`sim.node.commands.CommandGate`'s. Fast path (like
lockstep's, ``lockstep_burst_s``): each tick keeps stepping on the wall clock and, between
steps, waits on the torque subscription alone, so a command is applied as soon as it comes
rather than at the next timer tick. With the torque subscription at depth 1 only the newest
command is ever taken.

Command timeout and brake
-------------------------
The simulator brakes the arm as libfranka does when a control loop stops, instead of applying
a stale torque or none (gravity compensation minus joint damping, :mod:`sim.robot`): at
start until the first valid command, at once on a rejected command (wrong length or
non-finite: a NaN never leaves an earlier torque in force), and on the command timeout -- a
physics step that starts ``command_timeout_s`` or more of simulated time after the last valid
command (``command_timeouts`` counts each such silence once; a warning is logged). In
lockstep every answer steps the physics, so that happens only in the timeout steps of
``lockstep_on_timeout: step``. The first valid command releases the brake; stale commands
neither release it nor restart the timeout.
"""
