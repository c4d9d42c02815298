# The single-user image of the course for Zero to JupyterHub (values.yaml: singleuser.image).
# Build context: the root of the student edition (never the instructor's repository):
#   cd EDITION && docker build -f deploy/jupyterhub/image/Dockerfile -t REGISTRY/umirobot-course:TAG .
# The same three steps (apt.txt, requirements.txt + the package, postBuild) build the demo hub's
# environment (umirobot_edu/instructor/hub/environment.py) and are run in CI; this file itself never was.
FROM quay.io/jupyter/base-notebook:python-3.11

USER root
COPY deploy/jupyterhub/image/apt.txt /tmp/apt.txt
RUN apt-get update -qq \
 && grep -v '^#' /tmp/apt.txt | xargs apt-get install -y -qq --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/apt.txt

COPY . /tmp/course
# a normal install (not -e): nothing in the image points back at the build folder; with JupyterLab and
# cvxpy, the two extras the core install leaves out (environment.py's STUDENT_EXTRAS)
RUN pip install --no-cache-dir -r /tmp/course/deploy/jupyterhub/image/requirements.txt "/tmp/course[lab,cvxpy]" \
 && cd /tmp/course \
 && UMIROBOT_COURSE_TEMPLATE=/opt/umirobot-course bash deploy/jupyterhub/image/postBuild \
 && chmod -R a+rX /opt/umirobot-course \
 && rm -rf /tmp/course

USER ${NB_UID}
WORKDIR /home/${NB_USER}
