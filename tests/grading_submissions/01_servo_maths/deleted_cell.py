# The cell defining calibration_from_samples was deleted.
# delete-function: calibration_from_samples
# expect-fail: test_calibration_from_samples test_calibration_rejects_unmoved
pass
