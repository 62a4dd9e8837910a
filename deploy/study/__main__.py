import sys

from zentrack.deploy.study.cli import main

sys.exit(main())
