# Parameters for running the observer and the PID on a real robot (README: "Running on a real
# robot"). Only what differs from the built-in defaults (config/wip.yaml) is here; every other
# parameter keeps its default. Use it alone:
#   wip-observer --ros-args --params-file config/robot.yaml -r wip/imu:=/imu/data_raw ...
#
# The observer reads three topics (remap them to the drivers'):
#   wip/imu                 sensor_msgs/Imu: the gyro (angular_velocity.y, rad/s, about the
#                           wheel axle); may also carry the accelerometer
#   wip/accel               sensor_msgs/Imu: the accelerometer alone (orientation and
#                           angular_velocity covariance[0] = -1), specific force in m/s^2
#   wip/wheel/joint_states  sensor_msgs/JointState: joint ros.wheel_joint, position in rad
#                           (velocity optional: without it the rate comes from the counts)
# and publishes wip/estimate; the PID publishes wip/effort_controller/commands.
/**:
  ros__parameters:
    # The machine: measure these on the robot.
    wheel_radius: 0.1         # r [m]
    rho: 0.2                  # r / l: l = wheel axle to the pendulum's centre of mass
    zeta: 10.0                # pendulum mass / rim mass
    nu: 0.05                  # rolling resistance (dimensionless, docs/model.md)
    # The gains: keep false on a robot (true accepts gains whose linearised closed loop is
    # unstable; docs/model.md, "Stability check of the gains").
    allow_unstable_gains: false
    # The motor's peak torque, in units of ros.torque_scale N m: the PID never commands more,
    # so a diverging estimate cannot drive the wheel with more than the motor gives.
    torque_limit: 1.0
    ros:
      mode: realtime
      imu_frame: imu_link     # frame_id of both IMU topics: z along the pendulum, y the axle
      wheel_joint: wheel_joint
      watchdog_timeout: 0.1   # [s] the PID commands zero torque when estimates stop
      max_rate: 8.73          # [rad/s] gyro full scale (500 deg/s)
      max_accel: 14.7         # [m/s^2] accelerometer range (1.5 g)
    sensors:
      accel_definition: body  # what an accelerometer reads: the specific force in its frame
      mount_distance: 0.5     # accelerometer distance from the axle along the pendulum [units of l]
      model: datasheet        # the observer's noise figures (below) come from the datasheets
      timing: drivers         # for the simulated plant and wip-simulate: emulate the drivers
      gyro:                   # MPU-6000 at FS_SEL 1, DLPF_CFG 3
        full_scale_dps: 500.0
        noise_density: 0.005  # [deg/s/sqrt(Hz)]
        bandwidth_hz: 42.0
        rate_hz: 200.0
        stamp_offset_s: 0.0005
      accel:                  # MMA7361L at 1.5 g behind a 12-bit ADC
        range_g: 1.5
        noise_density_ug: 350.0
        bandwidth_hz: 400.0
        adc_bits: 12
        adc_vref: 3.3
        rate_hz: 100.0
        stamp_offset_s: 0.0008
      encoder:
        cpr: 4096             # counts per wheel revolution (after quadrature)
        rate_hz: 50.0
        stamp_offset_s: 0.001
    observer:
      method: ukf             # fuses each topic at its own stamps
      fusion:
        max_age: 0.03         # [s] > the slowest driver's period (50 Hz: 0.02 s) + its latency
        stale_timeout: 0.25   # [s] a silent topic makes /diagnostics WARN
