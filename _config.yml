# jupyter-book 1.x configuration. Notebooks are executed by papermill (`make book`)
# before the build, so jupyter-book itself never executes them.
title: "Demonstration-Guided Motion Planning, replicated"
author: the dgmp-book authors
copyright: "2026"
only_build_toc_files: true

execute:
  execute_notebooks: "off"

bibtex_bibfiles:
  - book/references.bib

sphinx:
  config:
    bibtex_reference_style: author_year
    html_show_copyright: false
    html_static_path: ["_mathjax"]
    mathjax_path: mathjax/tex-chtml.js
    suppress_warnings: ["mystnb.unknown_mime_type"]
    mathjax3_config:
      tex:
        macros:
          R: "\\mathbb{R}"

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  colab_url: ""
  thebe: false
