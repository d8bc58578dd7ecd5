"""The wheel reaches workers through a Ray runtime env: a check on a Ray node that lacks the
package.

Set up a bare Ray node (its own venv: Ray only, and virtualenv for pip runtime envs), start
it on loopback, build the wheel, then run this from a directory without ``fvsa_env/`` in
it (Ray puts the driver's working directory on the workers' path)::

    python3 -m venv /tmp/raynode && /tmp/raynode/bin/pip install "ray==2.61.0" virtualenv
    /tmp/raynode/bin/ray get-auth-token --generate   # the node's and the driver's token
    RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 /tmp/raynode/bin/ray start --head --block \\
        --node-ip-address=127.0.0.1 --port=6392 --num-cpus=2 --include-dashboard=false &
    maturin build --release -o /tmp/fvsa-wheel
    cd /tmp && python /path/to/benchmarks/ray_wheel_runtime_env.py --address 127.0.0.1:6392 \\
        --wheel /tmp/fvsa-wheel/fvsa_env-*.whl

It checks that a task cannot import the package without a runtime env; that with
``runtime_env={"py_modules": [WHEEL], "pip": [gymnasium]}`` it imports the wheel's copy
(Ray uploads the wheel and pip-installs it with its dependencies on the node); and that
``evaluate(..., ray=ADDRESS)`` over that connection gives the local run's records.
"""

from __future__ import annotations

import argparse
import glob
import time

from fvsa_env.benchmark.ray_eval import use_loopback


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--address", required=True, help="the bare node's head, host:port")
    p.add_argument("--wheel", required=True, help="the fvsa_env wheel (a glob is expanded)")
    p.add_argument("--gymnasium", default="gymnasium==1.2.2", help="pip requirement")
    args = p.parse_args(argv)
    wheels = sorted(glob.glob(args.wheel))
    if len(wheels) != 1:
        p.error(f"--wheel: expected one file, found {wheels}")
    use_loopback()
    import ray

    from fvsa_env import benchmark as ev

    def probe():
        import sys

        try:
            import fvsa_env

            return f"imports {fvsa_env.__file__}", sys.executable
        except ImportError as e:
            return f"ImportError: {e}", sys.executable

    ray.init(address=args.address, log_to_driver=False)
    bare = ray.get(ray.remote(probe).remote())
    ray.shutdown()
    print("no runtime env:  ", bare)

    t0 = time.perf_counter()
    runtime_env = {"py_modules": wheels, "pip": [args.gymnasium]}
    ray.init(address=args.address, log_to_driver=False, runtime_env=runtime_env)
    with_wheel = ray.get(ray.remote(probe).remote())
    print("with the wheel:  ", with_wheel)
    kw = dict(
        controllers=["analytic", "no-avoid"],
        episodes=24,
        num_envs=8,
        field="sparse",
        progress=False,
    )
    got = ev.evaluate(**kw, ray=args.address)  # runs over the connection above
    ray.shutdown()
    print(f"Ray run (runtime env set-up included): {time.perf_counter() - t0:.1f} s")
    want = ev.evaluate(**kw)
    same = got["episodes"] == want["episodes"] and got["controllers"] == want["controllers"]
    print("records identical to the local run:", same)
    ok = bare[0].startswith("ImportError") and "py_modules" in with_wheel[0] and same
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
