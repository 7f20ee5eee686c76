//! DYNAMIXEL Protocol 2.0.
