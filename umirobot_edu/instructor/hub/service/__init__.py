"""``umirobot-quiz``, the course's hub service: quiz attempts, uploads, feedback, the challenge and the survey.

JupyterHub runs it as a managed service (``python -m umirobot_edu.instructor.hub.service``, registered by
:func:`..config.configure`). One module per part:

* :mod:`.app`: the routes, the application and ``main``;
* :mod:`.handlers`: the handlers' base (the caller by their hub token, quotas, JSON);
* :mod:`.store`: what the service keeps on disk (attempts, uploads);
* :mod:`.feedback`: feedback published by an admin per student, each reading only their own;
* :mod:`.challenge`: the challenge's peer ballots, statements and hand-ins, and the anonymous survey.

Imported only by the hub's processes (it needs ``jupyterhub`` and ``tornado``).
"""
