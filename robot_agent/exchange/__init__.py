"""Map exchange (seed §4.3.3): versioned per-source tiles, an idempotent team-map merge, and
the payloads robots send each other (map deltas; pose and goals as beacons). Pure numpy."""

from robot_agent.exchange.payloads import MapDelta, PeerBeacon
from robot_agent.exchange.sync import MapExchange, PeerInfo
from robot_agent.exchange.team_map import FUSION_RULES, TeamMap, TileUpdate, register_fusion
from robot_agent.exchange.tiles import GridSpec, decode_tile, encode_tile

__all__ = [
    "FUSION_RULES",
    "GridSpec",
    "MapDelta",
    "MapExchange",
    "PeerBeacon",
    "PeerInfo",
    "TeamMap",
    "TileUpdate",
    "decode_tile",
    "encode_tile",
    "register_fusion",
]
