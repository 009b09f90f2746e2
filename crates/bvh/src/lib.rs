//! BVH motion capture files: parsing, writing, skeletons, forward kinematics, rotations and the FineMotion motion-feature pipeline.
