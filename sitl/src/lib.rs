//! rop-sitl: the software-in-the-loop fixed-wing plant and the neural-network adaptive autopilot.
