"""Sensing: the sensor models, the drivers' sample instants, the encoder slip test."""
