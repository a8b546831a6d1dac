"""Running pegtwin: brokers, service processes, the service shell."""
