"""Training loops: planner (scheduled training), tracker (Brax PPO), evaluator."""
