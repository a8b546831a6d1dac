"""The bus: the only package that imports paho-mqtt."""

from .client import Bus, BusError, BusStats
from .ownership import Ownership, rendezvous
from .url import BrokerURL, parse_broker_url

__all__ = ["BrokerURL", "Bus", "BusError", "BusStats", "Ownership", "parse_broker_url", "rendezvous"]
