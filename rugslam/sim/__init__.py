"""The rugged-forest simulator: world, actors, robot motion, sensors, recording."""
