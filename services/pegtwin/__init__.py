"""pegtwin: a live digital twin of English peg solitaire, streamed over MQTT."""

__version__ = "0.1.0"
