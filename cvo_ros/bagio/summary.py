"""What a bag holds, at a glance: topics, counts, duration, frames, pairs, episodes and scenes."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .frames import FrameSync, Pairer, bag_stream, carries_actions, pairing
from .reader import BagReader, TopicInfo
from .topics import Topics


@dataclass(frozen=True)
class BagSummary:
    """The contents of one bag. ``actions`` counts pairs per action name; ``collisions`` the
    pairs whose step collided; ``dropped`` / ``rejected`` the synchroniser's incomplete frames
    and out-of-order messages."""

    path: Path
    topics: dict[str, TopicInfo]
    messages: int
    start_ns: int
    duration_ns: int
    frames: int
    pairs: int
    episodes: int
    scenes: tuple[str, ...]
    actions: dict[str, int] = field(default_factory=dict)
    collisions: int = 0
    dropped: int = 0
    rejected: int = 0
    recovered: str | None = None

    @property
    def duration_s(self) -> float:
        return self.duration_ns * 1e-9

    def lines(self) -> list[str]:
        """A human-readable description, one line per item (the caller prints it)."""
        out = [
            f"bag {self.path}: {self.messages} messages over {self.duration_s:.3f} s",
            f"  frames {self.frames}, pairs {self.pairs}, episodes {self.episodes}, "
            f"scenes {', '.join(self.scenes) or '-'}",
        ]
        if self.actions:
            out.append("  pairs per action: " + ", ".join(f"{k} {v}" for k, v in sorted(self.actions.items()))
                       + f"; collisions {self.collisions}")
        if self.recovered:
            out.append(f"  recovered from a broken bag: {self.recovered}")
        if self.dropped or self.rejected:
            out.append(f"  dropped incomplete frames {self.dropped}, rejected messages {self.rejected}")
        width = max((len(t) for t in self.topics), default=0)
        out += [f"  {name:<{width}}  {info.count:>7}  {info.typename}" for name, info in sorted(self.topics.items())]
        return out


def summary(bag_path, *, topics: Topics = Topics(), pair_all: bool | None = None, recover: bool = False) -> BagSummary:
    """Describe a bag. Images are not decoded, so this is quick even on large bags.

    ``pair_all`` None pairs it as ``cvo eval`` does (``frames.pairing``: frame by frame when it
    carries no actions); True or False forces that. ``recover`` describes what survives of a
    killed recording (``recovered`` says what was wrong).
    """
    pairer = Pairer()
    frames = pairs = collisions = 0
    episodes, scenes, actions = set(), [], Counter()
    with BagReader(bag_path, recover=recover) as reader:
        options = pairing(not carries_actions(reader.topics, topics)) if pair_all is None else {"pair_all": pair_all}
        sync = FrameSync(eager=False, topics=topics, **options)
        for frame in bag_stream(reader, topics=topics, sync=sync, decode=False):
            frames += 1
            episodes.add(frame.episode)
            if frame.scene is not None and frame.scene not in scenes:
                scenes.append(frame.scene)
            pair = pairer.push(frame)
            if pair is not None:
                pairs += 1
                actions[pair.action.name.lower()] += 1
                collisions += pair.collision
        return BagSummary(
            path=Path(bag_path),
            topics=reader.topics,
            messages=reader.message_count,
            start_ns=reader.start_ns,
            duration_ns=reader.duration_ns,
            frames=frames,
            pairs=pairs,
            episodes=len(episodes),
            scenes=tuple(scenes),
            actions=dict(actions),
            collisions=collisions,
            dropped=sync.stats.dropped,
            rejected=sync.stats.rejected,
            recovered=reader.recovered,
        )
