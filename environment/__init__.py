"""The world: loads, arrivals, noise, work, feedback, and its wire and log contract."""
