"""Pure math: quaternions, rotations, poses, the camera model and the welding quantities."""
