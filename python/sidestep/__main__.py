"""python -m sidestep mc SCENARIO --runs N [--workers K | --dask ADDRESS] --out DIR"""

import sys

from .cli import main

sys.exit(main())
