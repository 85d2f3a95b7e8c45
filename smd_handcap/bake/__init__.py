"""The bake's maths without bpy: rotations (quaternions, Euler with Blender's filter),
pose-bone channels from target poses (`channels`), retargeting onto another skeleton
(`retarget`) and key reduction (`keys`). operators/bake.py reads the rig from Blender and
writes the keys; everything it computes lives here and is tested without bpy."""
