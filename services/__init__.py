"""hddpg's running services: the learner, the simulators, the evaluator, ``hddpg up``.

Every service process runs torch next to numpy on few cores. numpy's OpenBLAS threads
spin while torch's OpenMP threads work and the two slow each other down 2-10× (measured
in agents/README.md, "Speed"), so a service process caps OpenBLAS at one thread unless
the user set it. This must happen before numpy is first imported, hence here, at the top
of the package every service module lives in.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
