"""The shared bottom of jarc: custom types, gradient-safe numerics and the input checks. Every
other part of jarc may import it; it imports nothing of jarc."""
