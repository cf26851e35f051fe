"""Robot bridge: RobotTarget stream -> safety governor -> IK -> simulated Franka Panda (MuJoCo)."""
