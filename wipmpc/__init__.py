"""wipmpc: the IS-MPC whole-body controller for wheeled inverted pendulum robots with arms."""
