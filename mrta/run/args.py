"""Command-line arguments shared by `mrta run` (embedded) and `mrta launch` (distributed): light, no solver imports."""

from __future__ import annotations


def add_online_args(p, online_help: str) -> None:
    """`--online` and `--refit-delay D` (of `mrta run` and `mrta launch`)."""
    p.add_argument("--online", action="store_true", help=online_help)
    p.add_argument(
        "--refit-delay",
        type=int,
        default=None,
        metavar="D",
        help="--online (embedded, lock-step): a refit started at step k is used from step k + D "
        "(default: the scenario's [learner] refit_delay)",
    )
