"""Links between a controller process and a plant: co-simulation lock-step or CAN hardware."""
