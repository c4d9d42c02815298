# Zero to JupyterHub (Helm chart jupyterhub/jupyterhub 4.x, JupyterHub 5.x) for the course.
# Never installed on a cluster from here: CI parses it and checks the keys below (tests/test_hub_deploy.py).
#   helm repo add jupyterhub https://hub.jupyter.org/helm-chart/ && helm repo update
#   helm upgrade --install umirobot jupyterhub/jupyterhub --version 4.3.3 \
#     --namespace umirobot --create-namespace --values deploy/jupyterhub/values.yaml
# Step by step, and what to replace (REPLACE-ME), in docs/deploy.md.

hub:
  config:
    JupyterHub:
      # The university's single sign-on (OpenID Connect; the chart's hub image ships oauthenticator).
      # An LMS launch instead: authenticator_class: ltiauthenticator.lti13.auth.LTI13Authenticator
      authenticator_class: generic-oauth
    GenericOAuthenticator:
      client_id: REPLACE-ME
      client_secret: REPLACE-ME
      oauth_callback_url: https://hub.example.edu/hub/oauth_callback
      authorize_url: https://login.example.edu/oauth2/authorize
      token_url: https://login.example.edu/oauth2/token
      userdata_url: https://login.example.edu/oauth2/userinfo
      username_claim: preferred_username
      scope: [openid, profile, email]
    Authenticator:
      admin_users: [instructor]
      # the class roster (hub user names); or allow_all: true behind an LMS launch
      allowed_users: [alice, bob]

singleuser:
  image:
    # built from the student edition: deploy/jupyterhub/image/Dockerfile (never from the instructor's repository)
    name: registry.example.edu/umirobot-course
    tag: "2026.1"
    pullPolicy: IfNotPresent
  defaultUrl: /lab/tree/umirobot-course/index.ipynb
  # each start adds the course files a student lacks and never overwrites theirs
  lifecycleHooks:
    postStart:
      exec:
        command: [python, -m, umirobot_edu.course.workspace, /opt/umirobot-course, /home/jovyan/umirobot-course]
  cpu:
    guarantee: 0.5    # half a core: one student's live control loop with the view (docs/deploy.md, Sizing)
    limit: 1
  memory:
    guarantee: 1G
    limit: 2G
  storage:
    type: dynamic
    capacity: 2Gi
  networkPolicy:
    enabled: true
    egressAllowRules:
      # pip and git pulls of the edition; nothing on the cluster's private network
      nonPrivateIPs: true
      privateIPs: false

proxy:
  https:
    enabled: true
    hosts: [hub.example.edu]
    letsencrypt:
      contactEmail: instructor@example.edu

cull:
  enabled: true
  timeout: 3600
  every: 300

scheduling:
  userScheduler:
    enabled: true
  podPriority:
    enabled: true
  userPlaceholder:
    enabled: true
    replicas: 2

prePuller:
  hook:
    enabled: true
  continuous:
    enabled: true
