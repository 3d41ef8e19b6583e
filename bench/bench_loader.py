"""Figure 6: the bag loader: messages per second decoding a recorded MCAP bag into numpy arrays.

Records ``ftquad_run config/paper.yaml --record`` (10 s of sim time, in-process) once, then times
``ftquad_msgs_py.bag.loader.load_bag`` on it (every topic, best of 3) next to decoding the same messages
one by one with ``mcap_ros2`` (the usual way to read a ROS 2 MCAP bag in Python), in the same run.

    .venv/bin/python bench/bench_loader.py [--duration 10] [--bag DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import ROOT, command, figure, header, ros_environment
from ftquad_msgs_py.bag.loader import load_bag


def record(duration: float, directory: str) -> str:
    import rclpy
    from ftquad_control.tools.scenario_runner import run_scenario

    ros_environment()
    rclpy.init(args=[])
    try:
        out = str(Path(directory) / "bag")
        run = run_scenario(str(ROOT / "config" / "paper.yaml"), {"sim.duration": duration}, in_process=True, record=out)
        if not run.ok:
            raise RuntimeError(f"recording failed: {run.problems}")
        return out
    finally:
        rclpy.try_shutdown()


def per_message_decode(bag: str) -> tuple[int, float]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = sorted(Path(bag).glob("*.mcap")) if Path(bag).is_dir() else [Path(bag)]
    start = time.perf_counter()
    count = 0
    for file in files:
        with open(file, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, _channel, _message, decoded in reader.iter_decoded_messages():
                count += 1
                del decoded
    return count, time.perf_counter() - start


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--bag", default=None, help="an existing bag instead of recording one")
    args = parser.parse_args()
    header("Figure 6: bag loader (MCAP → numpy arrays)")
    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag or record(args.duration, tmp)
        loaded = load_bag(bag)
        messages = sum(loaded[topic].count for topic in loaded)
        files = list(Path(bag).rglob("*.mcap")) if Path(bag).is_dir() else [Path(bag)]
        size = sum(f.stat().st_size for f in files)
        print(f"  bag: {len(loaded)} topics, {messages} messages, {size / 1e6:.1f} MB")
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            load_bag(bag)
            best = min(best, time.perf_counter() - start)
        per_topic = {topic: min(_timed(lambda topic=topic: load_bag(bag, topics=[topic])) for _ in range(3))
                     for topic in loaded}
        nearly_empty = [per_topic[t] for t in loaded if loaded[t].count <= 10]
        scan = min(nearly_empty) if nearly_empty else 0.0  # a topic of a few messages: the file scan alone
        print(f"  per topic (load_bag(bag, topics=[topic]), best of 3, minus the file scan of {scan * 1e3:.0f} ms):")
        for topic in sorted(loaded, key=lambda t: -loaded[t].count):
            n, net = loaded[topic].count, max(per_topic[topic] - scan, 1e-6)
            if n > 100:
                print(f"    {topic:34s} {n:7d} messages {net * 1e3:7.1f} ms  {n / net:10.4g} messages/s")
        count, naive = per_message_decode(bag)
        print(f"  load_bag: {best:.3f} s; mcap_ros2 per-message decode: {naive:.3f} s for {count} messages")
        figure("bag loader throughput (load_bag, every topic)", messages / best, "messages/s",
               reproduce=command("bench_loader.py", f"--duration {args.duration:g}"),
               note=f"per-message mcap_ros2 decode in the same run: {count / naive:.4g} messages/s "
                    f"(load_bag is {naive / best * messages / count:.0f}× faster)")


if __name__ == "__main__":
    main()
