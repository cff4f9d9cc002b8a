import sys

from bishtorch.cli.main import main

sys.exit(main())
