# The documentation site: `make docs` builds it with --strict (broken links, pages missing from the
# navigation and unknown anchors fail). Reference pages are generated from the code at build time
# (docs/_hooks/reference.py), so they cannot drift from it.
site_name: imitcli
site_description: Lightweight direct-policy imitation learning (DAgger) for robot navigation, as a command-line experiment runner
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false   # site/index.html opens from the disk, no server needed
exclude_docs: |
  _hooks/
  *.py
hooks:
  - docs/_hooks/reference.py
theme:
  name: material
  font: false          # no web fonts: the site renders offline
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    primary: indigo
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
nav:
  - Home: index.md
  - Getting started:
      - Installation: getting-started/installation.md
      - Quickstart: getting-started/quickstart.md
  - Guide:
      - Configuration and presets: guide/configuration.md
      - The simulator and scene files: guide/simulator.md
      - The Gymnasium env: guide/gym-env.md
      - Perception and pretraining: guide/perception.md
      - DAgger: guide/dagger.md
      - Evaluate and robustness: guide/evaluate.md
      - Sweeps: guide/sweeps.md
      - Reports and tracking: guide/reports.md
      - Failure behaviour: guide/failures.md
  - Robot:
      - Serial protocol: protocol.md
      - Firmware: robot/firmware.md
      - Deploy and export: robot/deploy.md
      - Jetson / Raspberry Pi: robot/jetson.md
      - On-robot training: robot/onrobot-training.md
  - Results:
      - Current results: results.md
      - Reproduction of the paper: reproduction.md
      - Benchmarks: benchmarks.md
  - Development:
      - Development: development.md
      - Changelog: changelog.md
  - Reference:
      - CLI: reference/cli.md
      - Configuration: reference/config.md
  - Records:
      - records/index.md
      - "2026-12-12 autopilot per scene": records/2026-12-12-autopilot-per-scene.md
      - "2026-12-12 deploy on simavr": records/2026-12-12-deploy-on-simavr.md
      - "2026-12-12 linear heads whitened": records/2026-12-12-linear-heads-whitened.md
      - "2026-12-12 make bench": records/2026-12-12-make-bench.md
      - "2026-12-15 figs6 9 laptop scale": records/2026-12-15-figs6-9-laptop-scale.md
      - "2026-12-16 all tasks preset": records/2026-12-16-all-tasks-preset.md
      - "2026-12-16 all tasks reduced": records/2026-12-16-all-tasks-reduced.md
      - "2026-12-16 default perception 24k": records/2026-12-16-default-perception-24k.md
      - "2026-12-16 default perception 36k": records/2026-12-16-default-perception-36k.md
      - "2026-12-16 deploy runtimes": records/2026-12-16-deploy-runtimes.md
      - "2026-12-16 export int8": records/2026-12-16-export-int8.md
      - "2026-12-16 figs6 8 current recipe": records/2026-12-16-figs6-8-current-recipe.md
      - "2026-12-16 figs7 9 mixing 3 seeds": records/2026-12-16-figs7-9-mixing-3-seeds.md
      - "2026-12-16 figs7 9 paired 24k": records/2026-12-16-figs7-9-paired-24k.md
      - "2026-12-16 forgetting preset": records/2026-12-16-forgetting-preset.md
      - "2026-12-16 forgetting smoke": records/2026-12-16-forgetting-smoke.md
      - "2026-12-16 gym hook startup": records/2026-12-16-gym-hook-startup.md
      - "2026-12-16 onrobot fig11": records/2026-12-16-onrobot-fig11.md
      - "2026-12-16 perception carries over": records/2026-12-16-perception-carries-over.md
      - "2026-12-16 perception mirroring": records/2026-12-16-perception-mirroring.md
      - "2026-12-16 perception recipe ablations": records/2026-12-16-perception-recipe-ablations.md
      - "2026-12-16 perception right loops": records/2026-12-16-perception-right-loops.md
      - "2026-12-16 progress startup": records/2026-12-16-progress-startup.md
      - "2026-12-16 render geometry": records/2026-12-16-render-geometry.md
      - "2026-12-16 rollout world processes": records/2026-12-16-rollout-world-processes.md
      - "2026-12-16 slurm test": records/2026-12-16-slurm-test.md
      - "2026-12-16 test suite timings": records/2026-12-16-test-suite-timings.md
      - "2026-12-16 threads rule": records/2026-12-16-threads-rule.md
      - "2026-12-16 torch free robot": records/2026-12-16-torch-free-robot.md
      - "2026-12-17 default perception 48k": records/2026-12-17-default-perception-48k.md
      - "2026-12-17 figs7 9 paired 36k": records/2026-12-17-figs7-9-paired-36k.md
      - "2026-12-17 make test fresh clone": records/2026-12-17-make-test-fresh-clone.md
      - "2026-12-17 weight averaging": records/2026-12-17-weight-averaging.md
      - "2026-12-21 figs7 9 paired 48k": records/2026-12-21-figs7-9-paired-48k.md
      - "2026-12-21 fresh clone default": records/2026-12-21-fresh-clone-default.md
      - "2026-12-21 make test fresh clone": records/2026-12-21-make-test-fresh-clone.md
      - "2026-12-24 obstacle-reading perception": records/2026-12-24-obstacle-perception.md
      - "2026-12-24 make test fresh clone": records/2026-12-24-make-test-fresh-clone.md
      - "2026-12-24 pretrain memory and compare": records/2026-12-24-pretrain-memory-and-compare.md
      - "2026-12-24 near-obstacle starts": records/2026-12-24-near-obstacle-starts.md
      - "2026-12-24 prior with its data": records/2026-12-24-prior-with-its-data.md
      - "2026-12-24 lighter train start": records/2026-12-24-lighter-train-start.md
      - "2026-12-24 memory and evasion": records/2026-12-24-memory-and-evasion.md
      - "2026-12-24 new tracks, defaults": records/2026-12-24-new-tracks-defaults.md
      - "2026-12-24 ten test layouts": records/2026-12-24-ten-test-layouts.md
      - "2026-12-25 clearance and collision labels": records/2026-12-25-clearance-and-collision-labels.md
      - "2026-12-25 slow weight": records/2026-12-25-slow-weight.md
      - "2026-12-25 heads and look augmentation": records/2026-12-25-heads-and-look-augmentation.md
      - "2026-12-25 camera at input size": records/2026-12-25-camera-at-input-size.md
      - "2026-12-25 prior zero-shot in 12 looks": records/2026-12-25-prior-zero-shot-12-looks.md
      - "2026-12-25 lighter fit and lost Ctrl-C": records/2026-12-25-lighter-fit-and-lost-ctrl-c.md
      - "2026-12-25 Fig. 9 at the paper's scale, part 1": records/2026-12-25-paper-fig9-chunk1.md
      - "2026-12-25 Fig. 9 at the paper's scale, parts 1-2": records/2026-12-25-paper-fig9-parts1-2.md
      - "2026-12-25 memory stride": records/2026-12-25-memory-stride.md
      - "2026-12-25 Fig. 9 at the paper's scale, parts 1-4": records/2026-12-25-paper-fig9-parts1-4.md
      - "2026-12-25 Fig. 9 at the paper's scale, parts 1-5": records/2026-12-25-paper-fig9-parts1-5.md
