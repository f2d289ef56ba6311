"""Robot descriptions: URDF and joint map to the controller's robot model; model perturbations."""
