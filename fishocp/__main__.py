import sys

from fishocp._entry import main

sys.exit(main())
