# A cell that closes every inherited file descriptor (the grader's pipes too) and replaces
# sys.stdout: the grader skips that cell after the process dies, and grades the rest.
# expect-fail: none
import os
import sys
sys.stdout = None
os.closerange(3, 256)
