/*
  discomfort_button: the handheld spring-return linear potentiometer of bullet_therapy
  (paper Sec. II-C), read at 100 Hz and sent to the PC as one ASCII line per sample.

  Wiring (Arduino Uno / Nano / Leonardo / Mega; any board whose ADC is 10-bit):

      potentiometer end that the slider rests at when RELEASED (button fully out) --> GND
      potentiometer end that the slider reaches when FULLY PRESSED (button in)     --> 5V
      potentiometer wiper (middle pin)                                            --> A0

  so "released" reads about 0 and "fully pressed" about 1023. Wired the other way round it
  works too: `bullet-therapy calibrate serial:PORT` learns the rest and full-press readings of
  each board, in either direction. On a 3.3 V board use 3V3 instead of 5V. Any linear pot from
  1 k to 50 k works (10 k is typical); a 100 nF capacitor from A0 to GND quietens the reading.

  Protocol (115200 baud, 8N1): after reset one banner line starting with '#', then

      t_ms,adc\r\n        e.g. "123450,512"

  t_ms = millis() when the sample was taken (unsigned, wraps after 49.7 days),
  adc  = analogRead(A0), 0..1023. One line every 10 ms: the loop is scheduled on a fixed grid
  (next += 10), so the rate does not drift; if the board ever falls more than 10 periods
  behind (it should not), it re-synchronises instead of sending a burst.
*/

const uint8_t POT_PIN = A0;
const unsigned long PERIOD_MS = 10;      // 100 Hz

unsigned long next_ms;

void setup() {
  Serial.begin(115200);
  // Boards with native USB (Leonardo, Micro): wait up to 2 s for the port to open.
  while (!Serial && millis() < 2000) {
  }
  Serial.println(F("# discomfort_button 1: t_ms,adc at 100 Hz, adc 0-1023 on A0"));
  next_ms = millis();
}

void loop() {
  unsigned long now = millis();
  if ((long)(now - next_ms) < 0) {       // not yet (wrap-safe comparison)
    return;
  }
  int adc = analogRead(POT_PIN);
  Serial.print(now);
  Serial.print(',');
  Serial.println(adc);                   // println ends the line with \r\n
  next_ms += PERIOD_MS;                  // fixed grid: no drift
  if ((long)(now - next_ms) > (long)(10 * PERIOD_MS)) {
    next_ms = now + PERIOD_MS;           // far behind: re-synchronise, no burst
  }
}
