# The rbms guide. Build it with `mkdocs build --strict` (scripts/test does,
# into target/site) or browse it with `mkdocs serve`.
#
# Why MkDocs: rbms's users are mostly Python users, and the guide's code
# blocks are Python and shell, run by pytest (python/tests/test_docs.py).
# mdBook's `mdbook test` runs Rust blocks only. The built-in `readthedocs`
# theme needs nothing beyond `mkdocs` itself.
site_name: rbms guide
site_description: Reward Based Model Search — choose model parameters by the return of their planned policy
docs_dir: docs
site_dir: target/site
theme:
  name: readthedocs
  highlightjs: true
  hljs_languages:
    - rust
    - toml
extra_css:
  - extra.css
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code

nav:
  - Overview: index.md
  - Concepts: concepts.md
  - Command line: cli.md
  - Settings: settings.md
  - Python: python.md
  - Rust library: rust.md
  - Your own data: data.md
  - Experiments: experiments.md
  - Troubleshooting: troubleshooting.md
  - Results against the paper: results.md
  - Performance: performance.md

# Every link in the guide is relative and stays inside docs/. The result
# folders' own notes (docs/results/external/) are pages without a place in
# the navigation, reached by links.
not_in_nav: |
  results/**
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
