//! Teacher → imitation → RL for one track and method (being written).
