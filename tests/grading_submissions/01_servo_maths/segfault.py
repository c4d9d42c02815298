# A segmentation fault (reading address 0) in one function; a top-level one in another cell.
# expect-fail: test_pot_target_endpoints_subtract_min test_pot_target_matches_reference test_pot_target_never_crosses_limits test_pot_target_is_monotone test_pot_target_rejects_bad_calibration
import ctypes


def pot_to_joint_target(volts, v_min, v_max, q_min=-np.pi / 2, q_max=np.pi / 2):
    return ctypes.string_at(0)
# %%
import ctypes
ctypes.string_at(0)
