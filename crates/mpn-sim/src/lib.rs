//! The binning world: UR5-like arm, bowls, physics drop check, scripted demonstrator, camera.
