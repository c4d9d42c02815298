"""The course on JupyterHub: the students' environment, a namespace spawner, the demo hub.

* :mod:`.environment` builds the environment every student server runs in, from
  one *source* (the student edition; until ``umirobot-edu release`` exists, this
  repository): a wheel of the package installed (not editable) into a fresh
  venv with the image's ``requirements.txt``, then the image's ``postBuild``,
  which writes the course workspace template. The same steps build the
  Kubernetes image (``deploy/jupyterhub/image/``).
* :mod:`.sandbox` and :mod:`.spawner`: each single-user server runs under
  bubblewrap in its own user, PID, mount, IPC and UTS namespaces, as a uid of
  its own, with a private home, ``/tmp`` and ``/dev/shm``; the network stays
  the host's so the proxy reaches the server on loopback.
* :mod:`.demo` and :mod:`.cli`: ``umirobot-edu hub --demo --port PORT``.

Part of the instructor's tools: nothing here imports the robot packages.
See ``docs/deploy.md``.
"""
