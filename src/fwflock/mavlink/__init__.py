"""MAVLink: simulated vehicles and the follower companion that flies real autopilots."""
