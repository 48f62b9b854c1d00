"""The accelerator's gateware: MLP engine, interlock, top, and the engine's schedule."""
