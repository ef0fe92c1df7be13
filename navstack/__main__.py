import sys

from navstack.cli import main

sys.exit(main())
