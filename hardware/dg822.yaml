# Simulated RIGOL DG822 (channel 1 only) for pyvisa-sim.
#
# It answers the commands that hardware/generator.py sends, keeps state for the
# waveform, frequency, amplitude, offset, output load, voltage limits and output
# state, and reports unknown commands or out-of-range values through the SCPI error
# queue (:SYST:ERR?), as the real instrument does.
#
# Differences from the real DG800 (documented so that the driver handles both):
#   - the real :OUTP1:LOAD? answers 9.900000E+37 for high impedance; the simulation
#     answers INF;
#   - *RST and *CLS are accepted but do not restore the defaults;
#   - an out-of-range value queues -113 (the simulator reports every rejected
#     command the same way) instead of -222 "Data out of range".
spec: "1.1"
devices:
  DG822:
    eom:
      USB INSTR:
        q: "\n"
        r: "\n"
      TCPIP INSTR:
        q: "\n"
        r: "\n"
      TCPIP SOCKET:
        q: "\n"
        r: "\n"
      ASRL INSTR:
        q: "\n"
        r: "\n"
    error:
      error_queue:
        - q: ":SYST:ERR?"
          default: '0,"No error"'
          command_error: '-113,"Undefined header"'
    dialogues:
      - q: "*IDN?"
        r: "Rigol Technologies,DG822,DG8A000000001,00.02.05.00.00"
      - q: "*RST"
      - q: "*CLS"
      - q: "*OPC?"
        r: "1"
    properties:
      function:
        default: SIN
        getter:
          q: ":SOUR1:FUNC?"
          r: "{:s}"
        setter:
          q: ":SOUR1:FUNC {:s}"
        specs:
          valid: [SIN, SQU, RAMP, PULS, NOIS, DC, USER]
          type: str
      frequency:
        default: 1000.0
        getter:
          q: ":SOUR1:FREQ?"
          r: "{:.6E}"
        setter:
          q: ":SOUR1:FREQ {:f}"
        specs:
          min: 0.000001
          max: 25000000
          type: float
      amplitude:
        default: 5.0
        getter:
          q: ":SOUR1:VOLT?"
          r: "{:.6E}"
        setter:
          q: ":SOUR1:VOLT {:f}"
        specs:
          min: 0.002
          max: 20
          type: float
      offset:
        default: 0.0
        getter:
          q: ":SOUR1:VOLT:OFFS?"
          r: "{:.6E}"
        setter:
          q: ":SOUR1:VOLT:OFFS {:f}"
        specs:
          min: -10
          max: 10
          type: float
      load:
        default: "50"
        getter:
          q: ":OUTP1:LOAD?"
          r: "{:s}"
        setter:
          q: ":OUTP1:LOAD {:s}"
        specs:
          valid: ["50", "INF"]
          type: str
      limit_high:
        default: 10.0
        getter:
          q: ":OUTP1:VOLL:HIGH?"
          r: "{:.6E}"
        setter:
          q: ":OUTP1:VOLL:HIGH {:f}"
        specs:
          min: -10
          max: 10
          type: float
      limit_low:
        default: -10.0
        getter:
          q: ":OUTP1:VOLL:LOW?"
          r: "{:.6E}"
        setter:
          q: ":OUTP1:VOLL:LOW {:f}"
        specs:
          min: -10
          max: 10
          type: float
      limit_state:
        default: "OFF"
        getter:
          q: ":OUTP1:VOLL?"
          r: "{:s}"
        setter:
          q: ":OUTP1:VOLL {:s}"
        specs:
          valid: ["ON", "OFF"]
          type: str
      output:
        default: "OFF"
        getter:
          q: ":OUTP1?"
          r: "{:s}"
        setter:
          q: ":OUTP1 {:s}"
        specs:
          valid: ["ON", "OFF"]
          type: str
resources:
  USB0::0x1AB1::0x0643::DG8A000000001::INSTR:
    device: DG822
  TCPIP0::dg822.sim::INSTR:
    device: DG822
