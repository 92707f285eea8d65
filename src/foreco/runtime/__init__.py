"""Runtime: wire protocol, transports, controller, agent, link emulator and robot adapters."""
