import sys

from zentrack.deploy.experiments.study.cli import main

sys.exit(main())
