"""The simulated world: the static scene, agent sources, the crowd (replay / reactive), the robot, the
pymunk physics and its contacts, and the recorder every step writes to."""
