"""``python -m umirobot_edu.instructor.hub.service``: run the service (JupyterHub starts it so)."""
import sys

from umirobot_edu.instructor.hub.service.app import main

sys.exit(main())
