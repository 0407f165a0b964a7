"""The closed loop: the receding-horizon re-planner on the camera, the live loop over UDP."""
