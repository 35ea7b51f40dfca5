# Table of contents: prose pages live in book/, executable chapters in notebooks/.
# `make book` executes the notebooks in this order, except notebooks/results, which runs last
# (it reads the figures the chapters recorded).
format: jb-book
root: book/intro
parts:
  - caption: Chapters
    chapters:
      - file: notebooks/01_robot_and_tasks
      - file: notebooks/02_demonstrations
      - file: notebooks/03_learning
      - file: notebooks/04_guiding_path
      - file: notebooks/05_mcrrm
      - file: notebooks/06_sugar_experiment
      - file: notebooks/07_table_cleaning
      - file: notebooks/08_beyond
      - file: notebooks/09_time_monotone
      - file: notebooks/10_how_sure
  - caption: Results
    chapters:
      - file: notebooks/results
  - caption: Back matter
    chapters:
      - file: book/reproducing
      - file: notebooks/00_environment
      - file: book/references
