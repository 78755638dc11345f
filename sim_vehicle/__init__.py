"""A simulated Parrot Mambo that speaks MAVLink like PX4, for testing offboard control."""
