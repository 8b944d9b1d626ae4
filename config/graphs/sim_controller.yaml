# Simulator + passive DS impedance controller: a 1 kHz lockstep torque loop on simulated time.
# With no policy running, the controller's watchdog holds the pose the arm starts in.
#
#   emp-launch config/graphs/sim_controller.yaml
#   EMP_SCENE=empty ROS_DOMAIN_ID=17 emp-launch config/graphs/sim_controller.yaml
#
# Schema and behaviour: docs/launch.md. Relative paths resolve against this folder.
description: PyBullet FR3 stand-in + passive DS impedance controller (lockstep, sim time)
on_exit: stop_all
stop_timeout: 5.0
nodes:
  - name: sim
    module: sim.sim_node
    parameters:
      - scene: ${EMP_SCENE:-book_placing}
        mode: lockstep
        step_hz: 1000.0
  - name: controller
    module: emp_ros.controller_node
    parameters:
      - use_sim_time: true
