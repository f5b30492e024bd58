"""Observer node: fuses the sensor topics and publishes one estimate per control period."""
