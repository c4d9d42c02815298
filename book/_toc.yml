# The lectures as a website: the pages and their order (Jupyter Book 1, read by `umirobot-edu book`).
# index is the course index (umirobot_edu.course.launcher.course_index), written by the command;
# every other entry is a lecture notebook, named without its .ipynb. The command refuses a toc that
# leaves out a lecture or names one that is not there (tests/test_book.py checks it too).
format: jb-book
root: index
parts:
  - caption: Lectures
    chapters:
      - file: lectures/01_welcome_and_the_kit
      - file: lectures/02_servo_motors
      - file: lectures/03_electronics_and_arduino
      - file: lectures/04_master_interfaces
      - file: lectures/05_cad_for_grippers
      - file: lectures/06_rotations
      - file: lectures/07_quaternions
      - file: lectures/08_dh_forward_kinematics
      - file: lectures/09_differential_kinematics
      - file: lectures/10_task_space_control
      - file: lectures/11_quaternion_errors
      - file: lectures/12_constrained_control_qp
      - file: lectures/13_teleoperation_challenge
  - caption: On demand
    chapters:
      - file: lectures/on_demand/A_inverse_kinematics
      - file: lectures/on_demand/B_angular_velocity
