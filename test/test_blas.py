"""One BLAS thread per process, for the libraries loaded before the call and after it."""

import json
import subprocess
import sys


def test_every_blas_has_one_thread_whether_loaded_before_or_after_the_call():
    code = (
        "import json, numpy\n"
        "from sample_consensus.blas import one_blas_thread\n"
        "one_blas_thread()\n"
        "import scipy.linalg\n"                      # scipy's own OpenBLAS, loaded after
        "from threadpoolctl import threadpool_info\n"
        "print(json.dumps([(i['filepath'], i['num_threads']) for i in threadpool_info()]))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60, check=True)
    libraries = json.loads(result.stdout)
    assert len(libraries) >= 2, libraries                   # numpy's and scipy's
    assert all(threads == 1 for _, threads in libraries), libraries
