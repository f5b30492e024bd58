"""Observer node: pairs IMU and encoder readings, rejects bad ones, runs the wip_core observer and publishes the estimate."""
