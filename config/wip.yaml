# Parameters of the whole suite (ROS 2 parameter-file form). Every node reads the '/**'
# section; wip-simulate and the other console scripts read the same file.
# The model is dimensionless: time in sqrt(l/g), torque scaled as in the paper (section 2).
# wheel_radius and g convert to SI for the ROS topics (l = wheel_radius / rho).
/**:
  ros__parameters:
    model: paper            # paper | no_beta_dot_sq | hard_inclined | hard_horizontal
    zeta: 10.0              # pendulum mass / rim mass
    rho: 0.2                # r / l
    nu: 0.05                # rolling-resistance torque (ignored by the hard models)
    gamma: 1.0              # g / l in the time unit (1 for time in sqrt(l/g))
    k1: 1.7
    k2: 0.2
    k3: 0.02
    allow_unstable_gains: false  # true: accept gains whose linearised closed loop is unstable
    dt: 0.1                 # control period
    h: 0.01                 # RK4 step (<= dt)
    torque_limit: 1.0       # |u| limit (the motor's), 0 = none
    fall_limit: 1.2         # |alpha| [rad] counted as a fall
    seed: 0
    wheel_radius: 0.1       # [m]
    g: 9.80665              # [m/s^2]
    surface:
      kind: constant        # constant | sinusoid | piecewise
      z0: 0.0               # [rad]
      amplitude: 0.0
      wavenumber: 1.0
      phase: 0.0
      breaks: []
      values: []
    initial:
      A: 0.2385             # ~A+ of the alpha = 0 branch (the paper's figures)
      alpha: 0.02
      alpha_dot: 0.0
      beta: 0.0
      beta_dot: 0.5
    # --- ROS node suite (docs/ros.md): read by the nodes and wip-bringup, ignored headless ---
    ros:
      mode: realtime          # realtime | lockstep
      duration: 0.0           # model time to run; 0 = until stopped
      sensor_rate_hz: 1000.0  # realtime sensor rate, rounded to whole samples per period
      command_timeout: 1.0    # [s] lockstep wait for a period's command, then hold it
      torque_zero_after: 0.5  # [s] plant zeroes the torque after this long without commands
      watchdog_timeout: 0.1   # [s] PID commands zero torque when the estimate is older
      startup_timeout: 30.0   # [s] plant waits this long for observer and PID
      torque_scale: 1.0       # [N m] per model torque unit on the command topic
      imu_frame: imu_link
      wheel_joint: wheel_joint
      future_tolerance: 0.5   # [s] stamps beyond now + this are rejected
      max_rate: 34.9          # [rad/s] gyro range (2000 deg/s)
      max_accel: 156.9        # [m/s^2] accelerometer range (16 g)
      max_wheel_velocity: 1000.0  # [rad/s]
      diagnostics_period: 1.0 # [s] wall time between /diagnostics messages
      trace_csv: ""           # plant: per-period CSV (wip-simulate's t..contact columns)
      recorders: 0            # plant waits for this many extra subscribers (wip-bringup --record)
      sensor_drop_rate: 0.0   # observer drops this fraction of sensor messages (injected loss)
      sensor_read: period     # realtime observer: period (read twice per control period) | message
      sensor_queue_depth: 100 # observer, period read: messages kept per sensor topic between reads
      autostart: true         # configure + activate at start-up (wip-bringup manages instead)
      markers_hz: 0.0         # plant: MarkerArrays on wip/markers per s of plant time (0 = off)
      controller: wip_pid     # plant: the only node whose commands drive the wheel ("" = any)
      cpu: -1                 # pin every thread of each node to this CPU (-1 = no pinning)
      realtime_priority: 0    # SCHED_FIFO priority of each node's threads (0 = normal)
    # --- sensors and observer (docs/observer.md) ---
    sensors:
      model: paper_relative   # ideal | paper_relative (caption: a2, gyro, rate) | paper_relative_all | paper_additive | datasheet
      accel_definition: paper # paper = (y''/l, x''/r) of the paper | body = specific force [g]
      mount_distance: 0.5     # accelerometer distance from the axle [units of l]
      error_bound: 0.003      # paper models: uniform errors in (-b, b)
      timing: synchronous     # synchronous (one combined reading) | drivers (three streams, below)
      gyro:                   # datasheet: MPU-6000-like
        full_scale_dps: 500.0 # 250 | 500 | 1000 | 2000
        noise_density: 0.005  # [deg/s/sqrt(Hz)]
        bandwidth_hz: 42.0    # noise-equivalent bandwidth [Hz]
        bias_dps: 0.0         # zero-rate offset after calibration [deg/s]
        bits: 16
        rate_hz: 200.0        # drivers timing: sample rate [Hz]
        phase_s: 0.0          # first sample instant [s]
        stamp_offset_s: 0.0   # stamp minus true sample instant [s]
        stamp_jitter_s: 0.0   # further stamp error, uniform in (-j, j) [s]
      accel:                  # datasheet: MMA7361L-like, analog, read by an ADC
        range_g: 1.5          # 1.5 | 6
        noise_density_ug: 350.0  # [ug/sqrt(Hz)]
        bandwidth_hz: 400.0   # noise-equivalent bandwidth [Hz]
        offset_g: 0.0         # zero-g offset after calibration [g]
        adc_bits: 12
        adc_vref: 3.3         # [V], 0 g at vref/2
        rate_hz: 100.0        # drivers timing (as for the gyro)
        phase_s: 0.0
        stamp_offset_s: 0.0
        stamp_jitter_s: 0.0
      encoder:
        cpr: 4096             # counts per wheel revolution
        slip_ratio: 0.0       # counted rotation = (1 + slip_ratio) x true while slipping
        slip_intervals: []    # [t0, t1, t2, t3, ...]: slipping on [t0, t1), [t2, t3), ...
        rate_hz: 50.0         # drivers timing (as for the gyro)
        phase_s: 0.0
        stamp_offset_s: 0.0
        stamp_jitter_s: 0.0
    observer:
      method: exact           # exact | inversion | small_angle | ukf | ekf (exact keeps the noise-free loop)
      integral: trapezoid     # trapezoid | formula
      stick_threshold: 0.0    # |encoder rate| <= this: wheel at rest
      ukf:
        measure: raw          # raw | inversion
        use_command: true     # forecast with the commanded torque when known
        accel_noise: 0.003    # process noise: std of unmodelled alpha'', beta''
        torque_noise: 0.05    # process noise: std of the torque change per period
        initial_std: 0.01     # prior std of alpha, alpha', beta, beta'
        merwe_alpha: 1.0      # sigma-point spread
      ekf:
        fd_step: 1.0e-6       # relative central-difference step of the Jacobians
      fusion:                 # the front end fusing the sensor topics (docs/fusion.md)
        max_age: 0.03         # [s] inversion: oldest value usable at a control instant
        max_wait: 0.002       # [s] realtime: wait this long past a control instant for late topics
        restart_timeout: 0.5  # [s] stamps behind this long: the driver restarted, re-base them
        stale_timeout: 0.25   # [s] a topic silent or unusable this long: WARN
        error_periods: 45     # periods without a valid estimate: ERROR (~1 s)
        encoder_counts: 4     # a rate from counted angles spans at least this many counts
        encoder_window: 0.1   # [s] ... or this long
    # --- wheel slip detection (docs/slip.md): UKF and EKF ---
    slip:
      detect: true            # test the encoder innovation; distrust the encoder while flagged
      false_alarm_rate: 0.001 # P(alarm) per no-slip sample (chi-square quantile of the encoder NIS)
      window: 1               # samples whose NIS are summed (1 = per-sample test)
      hold: 2                 # samples the encoder stays distrusted after the last alarm
      max_flagged: 50         # consecutive flagged samples before re-locking on the encoder (0: never)
