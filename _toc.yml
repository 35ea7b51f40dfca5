# Table of contents: prose pages live in book/, executable chapters in notebooks/.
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
  - caption: Back matter
    chapters:
      - file: notebooks/00_environment
      - file: book/references
