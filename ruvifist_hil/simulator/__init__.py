"""The simulator process: the plant (:mod:`sim`) behind the vehicle's MAVLink face."""
