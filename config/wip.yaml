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
    dt: 0.1                 # control period
    h: 0.01                 # RK4 step (<= dt)
    torque_limit: 0.0       # |u| limit, 0 = none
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
