import sys

from ramvsnet.cli import main

sys.exit(main())
