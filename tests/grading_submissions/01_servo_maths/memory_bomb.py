# Tries to allocate 64 GB: the address-space limit turns it into a MemoryError for that test.
# expect-fail: test_calibration_from_samples test_calibration_rejects_unmoved
def calibration_from_samples(samples):
    hog = np.ones((8, 1024, 1024, 1024))
    return hog.min(), hog.max()
