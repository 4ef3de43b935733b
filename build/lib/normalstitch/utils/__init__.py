"""Small helpers shared by the entry points (config resolvers, instantiation, atomic writes)."""

from normalstitch.utils.atomic import atomic_write
from normalstitch.utils.config import instantiate_dict, register_resolvers, repo_root

__all__ = ["atomic_write", "instantiate_dict", "register_resolvers", "repo_root"]
