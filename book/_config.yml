# The lectures as a website: Jupyter Book 1's configuration, read by `umirobot-edu book`
# (umirobot_edu/course/book.py; docs/book.md says how to build and publish the site).
# Edit it as any Jupyter Book _config.yml; `umirobot-edu book` keeps three things as they must be:
#   - execute.execute_notebooks is "off": the command runs every lecture itself first, with the
#     viewer in its static mode, so each 3-D view is a snapshot the page carries;
#   - repository.url and the launch buttons come from --repository URL (empty: no Binder/Colab buttons);
#   - sphinx.config.mathjax_path points at the copy of MathJax the command puts into the site's
#     _static/ folder, so the maths renders with nothing fetched from outside the site.
title: "Teleoperated robots: the basics of design, fabrication, and control"
author: the umirobot-edu authors
copyright: "the umirobot-edu authors; the lectures' text CC BY 4.0, the code MIT"
logo: ""
# only the pages of _toc.yml: the lectures' folder also holds their checks and assets
only_build_toc_files: true
exclude_patterns: [_build, Thumbs.db, .DS_Store, "**.ipynb_checkpoints", "**/lecture_checks/**", "quizzes/**", ".responses/**"]

execute:
  execute_notebooks: "off"

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - dollarmath
    - substitution

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true
  extra_footer: "Built with <code>umirobot-edu book</code>: every lecture run once, its 3-D views frozen as snapshots."

# filled by --repository URL [--branch NAME]; with no repository the pages have no launch buttons
repository:
  url: ""
  path_to_book: ""
  branch: main

launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: ""
  colab_url: ""

sphinx:
  config:
    # MathJax 3 from inside the site (not a CDN): book.py copies it into _static/mathjax/
    mathjax_path: mathjax/tex-chtml.js
