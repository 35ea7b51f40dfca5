# Table of contents: prose pages live in book/, executable chapters in notebooks/.
format: jb-book
root: book/intro
parts:
  - caption: Chapters
    chapters:
      - file: notebooks/00_environment
  - caption: Back matter
    chapters:
      - file: book/references
