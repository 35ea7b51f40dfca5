# Table of contents: prose pages live in book/, executable chapters in notebooks/.
format: jb-book
root: book/intro
parts:
  - caption: Chapters
    chapters:
      - file: notebooks/01_robot_and_tasks
  - caption: Back matter
    chapters:
      - file: notebooks/00_environment
      - file: book/references
