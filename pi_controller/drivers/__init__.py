"""Device drivers of the hardware rig. Each takes its transport as an argument and touches
no pin, bus or device file at import time.

- `amt203`: AMT203-V absolute joint encoders over SPI.
- `quadrature`: the treadmill's AMT103 quadrature counter on two GPIOs.
- `ina219`: INA219 power sensors over I2C, and the thread that samples them.
- `pwm`: motor PWM outputs (gpiozero or kernel hardware PWM) and activation → duty.
"""
