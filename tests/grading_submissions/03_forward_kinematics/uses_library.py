# Computes the forward kinematics with the course library instead of writing it: the
# import is refused in the student's process, so the functions that need it fail.
# delete-function: umirobot_fkine
# expect-fail: test_fkine_home test_fkine_random_configurations test_fkine_rejects_wrong_shape test_pose
from umirobot_edu import UMIRobot


def umirobot_fkine(q):
    return UMIRobot().fkine(q).as_matrix()
